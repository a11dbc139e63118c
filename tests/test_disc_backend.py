"""Tests of the env's disc physics backend (`physics="disc"`, curve_env.disc_world) against pymunk's."""

from __future__ import annotations

import numpy as np
import pettingzoo.test as pzt
import pytest

import curve_env
from baselines import ReferencePolicy
from curve_env.config import EnvConfig
from curve_env.disc import Buffers
from curve_env.disc_world import DiscWorld
from curve_env.physics import COLLISION_SLOP, World
from curve_env.robot import RobotParams
from tests.test_claims import TWO_CURVES, run
from tests.test_physics import OVERLAP_TOL, WALL_TOL, grid_poses, stress_commands

P = RobotParams()
ARENA = np.array([2.0, 1.5])
POSITION_TOL = 1e-9
"""allowed difference from the pymunk world without contacts [m] (measured: 0 unicycle,
4e-19 holonomic)"""
OBS_TOL = 1e-6
"""allowed observation difference without contacts (float32 fields of order 1)"""
CONTACT_TOL = COLLISION_SLOP + POSITION_TOL
"""allowed position difference from the pymunk world over 3 s with contacts [m]: 0.5 mm, the
overlap pymunk leaves uncorrected (its collision slop; the disc solver leaves none), plus
float rounding"""


def placed_env(physics: str, actuation: str, pos, head, **config):
    """A parallel env whose robots stand at `pos` (n, 2) [m] with headings `head` (n,) [rad]
    (written into its world after the reset)."""
    env = curve_env.parallel_env(physics=physics, actuation=actuation, n_robots=len(pos),
                                 max_cycles=10**6, **config)
    env.reset(seed=0)
    slots = np.arange(len(pos))
    env._world.remove(slots)
    env._world.add(slots, np.asarray(pos, dtype=float), np.asarray(head, dtype=float))
    env._pipe.hinted[:] = False
    return env


def step_both(envs, motion: np.ndarray):
    """Step every env with the same motion actions (n, 2), no messages; returns their results."""
    return [env.step({a: env.encode_action(motion[i]) for i, a in enumerate(env.agents)})
            for env in envs]


# ------------------------------------------------------------------------------ API, config


@pytest.mark.parametrize("actuation", ["unicycle", "holonomic"])
def test_parallel_api(actuation):
    env = curve_env.parallel_env(physics="disc", actuation=actuation, n_robots=4, max_cycles=40,
                                 curves=["circle", "peanut"])
    pzt.parallel_api_test(env, num_cycles=50)
    env.reset(seed=0)
    assert isinstance(env._world, DiscWorld)
    env.close()


@pytest.mark.parametrize("bad", ["bullet", "Disc", "", None, 1, ("disc",)])
def test_bad_physics_raises_naming_it(bad):
    with pytest.raises(ValueError, match="physics"):
        EnvConfig.from_kwargs(physics=bad)
    with pytest.raises(ValueError, match="physics"):
        curve_env.parallel_env(physics=bad)


def test_pymunk_is_the_default():
    assert EnvConfig().physics == "pymunk"
    env = curve_env.parallel_env(n_robots=2)
    env.reset(seed=0)
    assert type(env._world) is World
    env.close()


def test_disc_world_checks_like_the_pymunk_world():
    worlds = [W(P, n_slots=3) for W in (World, DiscWorld)]
    for w in worlds:
        w.add(np.array([0]), np.array([[0.5, 0.5]]), np.array([0.0]))
    cases = [
        (lambda w: w.add(np.array([0]), np.array([[1.0, 1.0]]), np.array([0.0])), "occupied"),
        (lambda w: w.add(np.array([1]), np.array([[0.52, 0.5]]), np.array([0.0])), "overlaps"),
        (lambda w: w.add(np.array([1]), np.array([[0.01, 0.5]]), np.array([0.0])), "inside"),
        (lambda w: w.remove(np.array([2])), "empty"),
        (lambda w: w.step(np.full((3, 2), np.nan)), "slot 0: non-finite"),
        (lambda w: w.step_live(np.zeros((2, 2))), "live commands must have shape"),
    ]
    for call, match in cases:
        messages = []
        for w in worlds:
            with pytest.raises(ValueError, match=match) as err:
                call(w)
            messages.append(str(err.value))
        assert messages[0] == messages[1]
    with pytest.raises(ValueError, match="actuation"):
        DiscWorld(P, n_slots=2, actuation="tracked")
    for w in worlds:
        w.close()
        w.close()
        assert not w.state().alive.any()
        with pytest.raises(RuntimeError, match="closed"):
            w.step(np.zeros((3, 2)))


# ------------------------------------------------------------------------------ determinism


def test_episode_with_joins_and_leaves_is_deterministic():
    config = {"physics": "disc", "curves": TWO_CURVES, "n_robots": 8, "max_cycles": 400,
              "schedule": [{"t": 5, "add": 2}, {"t": 10, "remove": 2},
                           {"t": 12, "remove": ["robot_8"]}]}
    runs = []
    for _ in range(2):
        env = curve_env.parallel_env(**config)
        policy = ReferencePolicy(env)
        obs, _ = env.reset(seed=3)
        policy.reset()
        trace, sizes = [], set()
        while env.agents:
            obs, rew, term, trunc, _ = env.step(policy(obs))
            sizes.add(len(env.agents))
            trace.append((sorted(obs), b"".join(obs[a].tobytes() for a in sorted(obs)),
                          np.array([rew[a] for a in sorted(rew)]).tobytes(),
                          env.state().tobytes(), term, trunc))
        runs.append((trace, sizes, env.message_counters))
        env.close()
    (a, sizes, counters_a), (b, _, counters_b) = runs
    assert {7, 8, 10} <= sizes  # the joins and both leaves happened
    assert len(a) == len(b) == 400
    assert a == b
    assert counters_a == counters_b and counters_a.sent > 0


# ------------------------------------------------------------------------------ vs pymunk


@pytest.mark.parametrize("actuation", ["unicycle", "holonomic"])
def test_contact_free_trajectories_equal_pymunk(actuation):
    config = {"n_robots": 5, "max_cycles": 10**6, "actuation": actuation,
              "curves": ["circle", "ellipse"]}
    envs = [curve_env.parallel_env(physics=p, **config) for p in ("pymunk", "disc")]
    for env in envs:
        env.reset(seed=4)
    start = envs[0]._world.live().position
    travel = 0.0
    rng = np.random.default_rng(1)
    worst = {"position": 0.0, "velocity": 0.0, "heading": 0.0, "obs": 0.0, "reward": 0.0}
    for _ in range(120):
        if actuation == "unicycle":  # full wheel speeds, reversals: the drive limits bind
            motion = np.stack([rng.choice([-1.0, 1.0], 5), rng.choice([-1.0, 0.0, 1.0], 5)], 1)
        else:  # full accelerations that keep the robots near their spawn poses
            vel = envs[0]._world.live().velocity
            motion = np.clip(rng.uniform(-1, 1, (5, 2)) - 8.0 * vel, -1.0, 1.0)
        (obs_a, rew_a, *_), (obs_b, rew_b, *_) = step_both(envs, motion)
        a, b = (env._world.state() for env in envs)
        assert a.robot_contacts.sum() + a.wall_contacts.sum() == 0  # precondition
        assert b.robot_contacts.sum() + b.wall_contacts.sum() == 0
        worst["position"] = max(worst["position"], np.abs(a.position - b.position).max())
        worst["velocity"] = max(worst["velocity"], np.abs(a.velocity - b.velocity).max())
        worst["heading"] = max(worst["heading"], np.abs(a.heading - b.heading).max())
        assert list(obs_a) == list(obs_b)
        worst["obs"] = max(worst["obs"], max(np.abs(obs_a[k] - obs_b[k]).max() for k in obs_a))
        worst["reward"] = max(worst["reward"], max(abs(rew_a[k] - rew_b[k]) for k in rew_a))
        travel = max(travel, np.linalg.norm(a.position[a.alive] - start, axis=1).max())
    assert travel > 0.02  # they did move [m]
    for env in envs:
        env.close()
    assert worst["position"] <= POSITION_TOL and worst["velocity"] <= POSITION_TOL, worst
    assert worst["heading"] <= POSITION_TOL, worst
    assert worst["obs"] <= OBS_TOL and worst["reward"] <= 1e-9, worst


CONTACT_CASES = {  # actuation, poses, headings, motion actions held for 3 s
    "push": ("unicycle", [[0.8, 0.75], [0.9, 0.75]], [0.0, 0.0], [[1.0, 0.0], [0.0, 0.0]]),
    "glancing": ("unicycle", [[0.8, 0.75], [1.0, 0.77]], [0.0, 0.0], [[1.0, 0.0], [0.0, 0.0]]),
    "grazing": ("unicycle", [[0.8, 0.75], [1.0, 0.81]], [0.0, 0.0], [[1.0, 0.0], [0.0, 0.0]]),
    "head-on": ("unicycle", [[0.8, 0.75], [1.0, 0.75]], [0.0, np.pi], [[1.0, 0.0], [1.0, 0.0]]),
    "wall slide": ("unicycle", [[1.0, 0.1], [0.3, 0.75]], [-np.pi / 4, 0.0],
                   [[1.0, 0.0], [0.0, 0.0]]),
    "corner": ("unicycle", [[0.2, 0.1], [0.3, 0.75]], [-3 * np.pi / 4, 0.0],
               [[1.0, 0.0], [0.0, 0.0]]),
    "holonomic push": ("holonomic", [[0.8, 0.75], [0.9, 0.75]], [0.0, 0.0],
                       [[1.0, 0.0], [0.0, 0.0]]),
    "holonomic head-on": ("holonomic", [[0.6, 0.75], [1.4, 0.75]], [0.0, 0.0],
                          [[1.0, 0.0], [-1.0, 0.0]]),
    "holonomic wall": ("holonomic", [[1.0, 0.3], [0.3, 0.75]], [0.0, 0.0],
                       [[0.3, -1.0], [0.0, 0.0]]),
    "holonomic corner": ("holonomic", [[0.3, 0.3], [1.3, 0.75]], [0.0, 0.0],
                         [[-0.7, -0.7], [0.0, 0.0]]),
}


@pytest.mark.parametrize("case", list(CONTACT_CASES))
def test_contacts_stay_within_half_a_millimetre_of_pymunk(case):
    """Not the same contact solver (pymunk: 0.5 mm slop, joints and contacts solved together,
    friction torques), so a tolerance; measured over 3 s: 0.09-0.27 mm, and 0.5 mm for the
    holonomic robot pressed into a wall (pymunk lets it sink by exactly its 0.5 mm slop)."""
    actuation, pos, head, motion = CONTACT_CASES[case]
    envs = [placed_env(p, actuation, pos, head) for p in ("pymunk", "disc")]
    touched, worst = 0, 0.0
    for _ in range(60):
        step_both(envs, np.asarray(motion))
        a, b = (env._world.state() for env in envs)
        worst = max(worst, np.abs(a.position - b.position).max())
        touched += int(a.robot_contacts.sum() + a.wall_contacts.sum())
        assert a.robot_contacts.tolist() == b.robot_contacts.tolist()
        assert a.wall_contacts.tolist() == b.wall_contacts.tolist()
    for env in envs:
        env.close()
    assert touched > 10  # the contact lasted
    assert worst <= CONTACT_TOL, f"{worst * 1e3:.4f} mm"


def test_turning_into_a_wall_is_the_known_exception():
    """A unicycle robot turning while driven almost straight into a wall drifts furthest from
    pymunk (pymunk's drive presses harder, so its friction holds the robot longer): measured
    1.35 mm after 3 s."""
    envs = [placed_env(p, "unicycle", [[0.2, 0.1], [0.3, 0.75]], [-2.5, 0.0])
            for p in ("pymunk", "disc")]
    for _ in range(60):
        step_both(envs, np.array([[1.0, 0.3], [0.0, 0.0]]))
    a, b = (env._world.state() for env in envs)
    assert 0.0005 < np.abs(a.position - b.position).max() < 0.0015
    for env in envs:
        env.close()


@pytest.mark.parametrize("protocol", ["paper", "safe"])
def test_reference_admission_outcomes_equal_on_both_backends(protocol):
    """Two curves (N = 5 and 4), 10 robots, 2 join at 20 s and one leaves at 35 s: the reference
    controller admits the same robots per curve on both backends and leaves the same number
    refused, with the paper's protocol (5 + 4, 2 refused) and with the default, 'safe' (which
    fills the curves more slowly: 4 + 4 at 50 s), the referee never overriding it."""
    results = []
    for physics in ("pymunk", "disc"):
        cfg = {"curves": TWO_CURVES, "n_robots": 10, "physics": physics, "protocol": protocol,
               "schedule": [{"t": 20, "add": 2}, {"t": 35, "remove": 1}]}
        m = run(cfg, seconds=50.0, seed=1, settle=30.0)
        results.append((m["admitted"], m["refused"], m["refusals"], list(m["load_max"]),
                        m["referee_rejected"]))
    assert results[0] == results[1]
    admitted, refused, _, load_max, overrides = results[0]
    if protocol == "paper":
        assert list(admitted.values()) == [5, 4] and load_max == [5, 4]
        assert refused == 2
    else:
        assert overrides == 0 and load_max[1] == 4 and sum(admitted.values()) >= 8


@pytest.mark.parametrize("actuation", ["unicycle", "holonomic"])
def test_hundred_jammed_robots_keep_the_invariants(actuation):
    """100 robots at their limits piled into the centre, corners and walls (the pymunk world's
    stress test): no overlap or wall penetration beyond the physics tests' bounds, contacts
    counted; work arrays grown from one row give bitwise the same run (the Verlet list, its
    touched-pair log and its rebuilds within a step: holonomic robots move 25 mm per step).
    Measured over 900 steps: overlap 1.27 mm (unicycle), 1.81 mm (holonomic), no wall
    penetration (pymunk's world, tests/test_physics.py: < 1.4 / 2.4 mm and < 1.1 / 1.5 mm)."""
    rng = np.random.default_rng(0)
    worlds = [DiscWorld(P, n_slots=100, actuation=actuation) for _ in range(2)]
    worlds[1]._buffers = Buffers(100, pairs=1)
    slots, pos, head = grid_poses(100, rng)
    for w in worlds:
        w.add(slots, pos, head)
    iu, ju = np.triu_indices(100, 1)
    worst_overlap = worst_wall = 0.0
    contacts = 0
    for k in range(900):
        state = worlds[0].state()
        cmd = stress_commands(state, k, rng, actuation)
        for w in worlds:
            w.step(cmd)
        a, b = (w.state() for w in worlds)
        for name in ("position", "velocity", "heading", "robot_contacts", "wall_contacts"):
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), (k, name)
        x = a.position
        assert np.isfinite(x).all() and np.isfinite(a.velocity).all()
        worst_wall = max(worst_wall, np.max(P.radius - x), np.max(x - (ARENA - P.radius)))
        gaps = np.linalg.norm(x[iu] - x[ju], axis=1)
        worst_overlap = max(worst_overlap, 2 * P.radius - gaps.min())
        contacts += int(a.robot_contacts.sum())
        assert (a.robot_contacts <= 6).all()  # discs of one size touch at most six at once
    print(f"{actuation}: overlap {worst_overlap * 1e3:.3f} mm, wall {worst_wall * 1e3:.3f} mm, "
          f"{contacts} robot contacts")
    assert contacts > 10_000  # the jams happened
    assert worst_overlap < OVERLAP_TOL and worst_wall < WALL_TOL, (worst_overlap, worst_wall)
