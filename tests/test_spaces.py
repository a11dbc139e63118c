"""Observation spaces: tight bounds that clip nothing that occurs, the normalised and Dict modes."""

from __future__ import annotations

import math
import os

import numpy as np
import pettingzoo.test as pzt
import pytest

import curve_env
from baselines import ReferencePolicy
from curve_env.env import CurveTrackingEnv
from curve_env.spaces import LENGTH_SCALE, NORMALIZED_DISTANCE, SPEED_MARGIN
from training.vec_env import ObsTransform

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

# continuous fields whose values only reach a bound when the bound is loose, never genuinely;
# the others reach theirs by definition (a circle's constant curvature, u_d, the desired speed
# without a profile, a lone robot's ring gap L, flags and ids)
NEVER_AT_BOUND = ("velocity", "angular_velocity", "curve_distance", "curve_point", "preview")


def random_actions(env, obs, rng):
    """Random actions, the forward command biased to full speed."""
    act = {a: rng.uniform(-1, 1, 9).astype(np.float32) for a in env.agents}
    for a_i in act.values():
        a_i[0] = rng.uniform(0.5, 1.0)
    return act


def jam_actions(env, obs, rng):
    """Every robot heads for the arena's centre at full speed: a jam where robots get pushed."""
    rec = env.record
    to_centre = 0.5 * np.asarray(env.cfg.arena) - rec.position
    act = np.zeros((len(rec.slots), 9), dtype=np.float32)
    act[:, 2:] = -1.0
    if env.cfg.actuation == "unicycle":
        turn = np.arctan2(to_centre[:, 1], to_centre[:, 0]) - rec.heading
        act[:, 0] = 1.0
        act[:, 1] = np.clip(2.0 * ((turn + np.pi) % (2 * np.pi) - np.pi), -1.0, 1.0)
    else:
        act[:, :2] = to_centre / np.linalg.norm(to_centre, axis=1, keepdims=True)
    return {env.possible_agents[s]: act[i] for i, s in enumerate(rec.slots)}


def unclipped_episode(env: CurveTrackingEnv, policy, seed: int) -> np.ndarray:
    """All observation rows of one episode with the env's clipping switched off; `policy` is
    a ReferencePolicy or a function (env, obs, rng) -> actions."""
    env.task._low[:] = -np.inf  # the task clips the rows it builds
    env.task._high[:] = np.inf
    obs, _ = env.reset(seed=seed)
    if isinstance(policy, ReferencePolicy):
        policy.reset()
    rng = np.random.default_rng(seed)
    rows = [np.stack(list(obs.values()))]
    while env.agents:
        act = policy(obs) if isinstance(policy, ReferencePolicy) else policy(env, obs, rng)
        obs, *_ = env.step(act)
        if obs:
            rows.append(np.stack(list(obs.values())))
    return np.concatenate(rows)


def check_inside(env: CurveTrackingEnv, rows: np.ndarray) -> None:
    lay = env.layout
    low, high = lay.low.astype(np.float64), lay.high.astype(np.float64)
    outside = (rows < low) | (rows > high)
    names = [n for n, sl in lay.slices.items() if outside[:, sl].any()]
    assert not names, f"unclipped values outside the bounds in {names}"
    for name in NEVER_AT_BOUND:
        sl = lay[name]
        at = (rows[:, sl] == low[sl]) | (rows[:, sl] == high[sl])
        assert not at.any(), f"{name} sits at its bound"
    nb = lay.neighbours(rows)
    present = nb[..., 0] > 0
    r = lay.ranges
    assert np.all(np.abs(nb[..., 1:3][present]) < r.neighbour_distance)
    assert np.all(np.abs(nb[..., 3:5][present]) < 2 * r.speed)


@pytest.mark.parametrize("actuation", ["unicycle", "holonomic"])
def test_random_actions_and_a_jam_stay_inside_the_tight_bounds(actuation):
    env = CurveTrackingEnv(curves=["circle", "peanut"], n_robots=40, actuation=actuation,
                           max_cycles=300)
    check_inside(env, unclipped_episode(env, random_actions, seed=2))
    rows = unclipped_episode(env, jam_actions, seed=0)
    check_inside(env, rows)
    # the jam pushes robots beyond their own top speed (measured 1.26 x unicycle, 1.01 x
    # holonomic here; up to 2.5 x in `curve_env.physics`): the margin on speeds is needed
    top = env.cfg.robot.max_speed if actuation == "unicycle" else env.cfg.robot.holonomic_max_speed
    assert np.hypot(*rows[:, env.layout["velocity"]].T).max() > top


@pytest.mark.parametrize("curves", [["rounded_rectangle", "warehouse_loop"], "station_loop"])
def test_reference_episode_stays_inside_the_tight_bounds(curves):
    """Curves longer than the old 4 m clip (ring gap L when alone) and a speed profile."""
    env = CurveTrackingEnv(curves=curves, n_robots=6, max_cycles=600)
    rows = unclipped_episode(env, ReferencePolicy(env), seed=4)
    check_inside(env, rows)
    gaps = rows[:, env.layout["ring_gap"]]
    assert gaps.max() <= env.lengths.max() + 1e-6


def test_bounds_follow_the_config():
    env = CurveTrackingEnv(curves=["circle", "flower"], arena=(2.0, 1.5), sensing_radius=0.4)
    r, robot = env.layout.ranges, env.cfg.robot
    assert r.distance == pytest.approx(2.5)  # the arena's diagonal (the curves lie inside)
    assert r.curvature == pytest.approx(max(1.0 / c.min_radius for c in env.curves))
    assert r.ring_gap == pytest.approx(env.lengths.max())
    assert r.spacing == pytest.approx(env.spacings.max())
    assert r.neighbour_distance == 0.4
    assert r.speed == pytest.approx(SPEED_MARGIN * robot.max_speed)
    lay = env.layout
    assert lay.high[lay["curve_curvature"]][0] >= r.curvature  # float32 rounded outward
    assert lay.low[lay["curve_curvature"]][0] <= -r.curvature
    holo = CurveTrackingEnv(actuation="holonomic").layout.ranges
    assert holo.speed == pytest.approx(SPEED_MARGIN * robot.holonomic_max_speed)


def test_batched_env_has_the_envs_bounds():
    cfg = {"curves": "circle", "n_robots": 4}
    batched = curve_env.batched_env(1, **cfg)
    env = CurveTrackingEnv(**cfg)
    assert np.array_equal(batched.layout.low, env.layout.low)
    assert np.array_equal(batched.layout.high, env.layout.high)
    assert batched.single_observation_space == env.observation_space("robot_0")
    with pytest.raises(ValueError, match="obs_mode"):
        curve_env.batched_env(1, **cfg, obs_mode="dict")


def rollout(mode: str, seed: int = 3, steps: int = 60):
    env = curve_env.parallel_env(curves="circle", n_robots=4, max_cycles=steps, obs_mode=mode)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs]
    while env.agents:
        obs, *_ = env.step({a: rng.uniform(-1, 1, 9).astype(np.float32) for a in env.agents})
        out.append(obs)
    return env, out


def test_normalized_is_the_raw_row_normalised_and_inside_minus_one_one():
    raw_env, raw = rollout("raw")
    env, norm = rollout("normalized")
    space = env.observation_space("robot_0")
    assert np.all(space.low >= -1.0) and np.all(space.high <= 1.0)
    for r, n in zip(raw, norm):
        assert r.keys() == n.keys()
        for a in r:
            assert np.array_equal(n[a], raw_env.layout.normalize(r[a]))
            assert space.contains(n[a])
    lay = env.layout
    x = np.zeros(lay.size, dtype=np.float32)
    x[lay["curve_distance"]] = 0.27e-3  # the reference's settled distance [m]
    x[lay["curve_point"]] = (1.0, -2.0)
    y = lay.normalize(x)
    x_d = 0.27e-3 / NORMALIZED_DISTANCE
    assert y[lay["curve_distance"]][0] == pytest.approx(x_d / (1 + x_d), rel=1e-6)
    assert y[lay["curve_distance"]][0] > 0.2  # what a policy sees of a settled robot
    assert 0.27e-3 / lay.ranges.distance < 1e-3  # what a bounds-based rescaling leaves of it
    p = np.array([1.0, -2.0]) / LENGTH_SCALE
    assert y[lay["curve_point"]] == pytest.approx(p / (1 + np.abs(p)), rel=1e-6)


def test_settled_reference_distance_reads_large_when_normalised():
    """Run the reference controller (raw observations) until it settles on a circle: its
    distance, normalised, is >= 0.1, while a bounds-based rescaling of the raw row gives < 1e-3."""
    env = CurveTrackingEnv(curves="circle", n_robots=6, max_cycles=600)
    pol = ReferencePolicy(env)
    obs, _ = env.reset(seed=1)
    pol.reset()
    for _ in range(env.max_cycles - 1):
        obs, *_ = env.step(pol(obs))
    rows = np.stack(list(obs.values()))
    lay = env.layout
    admitted = rows[:, lay["status"].start] > 0
    assert admitted.all()
    d = rows[:, lay["curve_distance"].start]
    rescaled = 2 * (d - lay.low[3]) / (lay.high[3] - lay.low[3]) - 1  # RescaleObservation
    assert np.abs(rescaled).max() < 1e-3
    assert np.abs(lay.normalize(rows)[:, lay["curve_distance"].start]).min() >= 0.1


def test_dict_mode_is_views_of_the_raw_row():
    _, raw = rollout("raw")
    env, dic = rollout("dict")
    space = env.observation_space("robot_0")
    assert list(space.spaces) == list(env.layout.slices)
    for r, d in zip(raw, dic):
        for a in r:
            assert space.contains(d[a])
            groups = list(d[a].values())
            owner = groups[0].base  # views of one array, no copies
            assert owner is not None and all(g.base is owner for g in groups)
            assert np.array_equal(np.concatenate(groups), r[a])


@pytest.mark.parametrize("mode", ["normalized", "dict"])
def test_parallel_api_in_each_mode(mode):
    env = curve_env.parallel_env(curves="circle", n_robots=4, max_cycles=60, obs_mode=mode,
                                 schedule=[{"t": 1.0, "add": 1}, {"t": 2.0, "remove": 2}])
    pzt.parallel_api_test(env, num_cycles=60)


def test_raw_readers_refuse_other_modes():
    with pytest.raises(ValueError, match="obs_mode"):
        curve_env.parallel_env(obs_mode="scaled")
    env = CurveTrackingEnv(obs_mode="normalized")
    with pytest.raises(ValueError, match="obs_mode"):
        ReferencePolicy(env)
    with pytest.raises(ValueError, match="obs_mode"):
        ObsTransform.for_env(env, "motion")


def test_motion_transform_takes_the_layouts_scales():
    env = CurveTrackingEnv(curves="circle", n_robots=3)
    obs, _ = env.reset(seed=0)
    x = np.stack(list(obs.values()))
    t = ObsTransform.for_env(env, "motion")
    y = t(x)
    robot, lay = env.cfg.robot, env.layout
    assert y[:, 0] == pytest.approx(x[:, 0] / robot.max_speed, rel=1e-6)
    assert y[:, 2] == pytest.approx(x[:, 2] / robot.max_omega, rel=1e-6)
    assert y[:, 3] == pytest.approx(x[:, 3] / LENGTH_SCALE, rel=1e-6)
    assert np.array_equal(t.describe()["scale"], lay.scale[t.describe()["index"]].tolist())
    assert math.isclose(y[0, -1], math.tanh(x[0, 3] / 0.02), rel_tol=1e-6)


@pytest.mark.parametrize("mode", ["normalized", "dict"])
def test_single_robot_view_gives_each_mode(mode):
    """The view's reference controller reads raw rows; the learner gets its mode."""
    import gymnasium

    env = gymnasium.make("curve_env/SingleRobot-v0", obs_mode=mode, neighbours=2)
    raw = gymnasium.make("curve_env/SingleRobot-v0", neighbours=2)
    o, _ = env.reset(seed=5)
    r, _ = raw.reset(seed=5)
    for _ in range(20):
        assert env.observation_space.contains(o)
        expected = env.unwrapped.multi.layout.view(r, mode)
        if mode == "dict":
            assert all(np.array_equal(o[k], expected[k]) for k in expected)
        else:
            assert np.array_equal(o, expected)
        a = env.action_space.sample()
        o, *_ = env.step(a)
        r, *_ = raw.step(a)
