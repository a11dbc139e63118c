"""Tests of curve_env.batched and training.batched_vec_env: invariants, equivalence, determinism."""

from __future__ import annotations

import numpy as np
import pytest

import curve_env
from curve_env import batched, physics, rewards
from curve_env.batched import BatchedSim
from curve_env.env import REWARD_INFO_KEYS
from curve_env.robot import RobotParams
from training.batched_vec_env import BatchedCurveVecEnv
from training.vec_env import CurveVecEnv, ObsTransform

R = RobotParams().radius
ARENA = np.array([2.0, 1.5])
LIMIT = 0.0015
"""allowed robot overlap and wall penetration [m]"""
POSITION_TOL = 1e-9
"""allowed position difference from the pymunk world without contacts [m] (measured: 0)"""
OBS_TOL = 1e-6
"""allowed observation difference (float32 fields of order 1) (measured: 0)"""
TARGETS = np.array([[1.0, 0.75], [0.0, 0.0], [2.0, 1.5], [2.0, 0.0], [0.0, 1.5], [1.0, 0.0]])


def seek(sim: BatchedSim, target: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Full-speed motion actions (B, n, 2) steering every robot to `target`; 20% random extremes."""
    B, n = sim.n_arenas, sim.n_robots
    d = target - sim.position
    bearing = np.angle(np.exp(1j * (np.arctan2(d[..., 1], d[..., 0]) - sim.heading.reshape(B, n))))
    forward = np.where(np.cos(bearing) >= 0.0, 1.0, -1.0)
    act = np.stack([forward, np.clip(3.0 * np.sin(bearing) * forward, -1.0, 1.0)], axis=-1)
    noise = rng.random((B, n)) < 0.2
    act[noise] = rng.choice([-1.0, 0.0, 1.0], size=(int(noise.sum()), 2))
    return act


# ---------------------------------------------------------------------------- physics


def test_constants_are_the_pymunk_worlds():
    from curve_env.scenario import SPAWN_CLEARANCE

    assert batched.DRIVE_ACCEL == physics.DRIVE_ACCEL
    assert batched.TURN_ACCEL == physics.TURN_ACCEL
    assert batched.ROBOT_ROBOT_FRICTION == physics.ROBOT_ROBOT_FRICTION
    assert batched.ROBOT_WALL_FRICTION == physics.ROBOT_WALL_FRICTION
    assert batched.SPAWN_CLEARANCE == SPAWN_CLEARANCE


def test_invariants_jammed_at_full_speed():
    sim = BatchedSim(4, {"n_robots": 10, "max_cycles": 10**6}, seed=0)
    sim.reset()
    rng = np.random.default_rng(0)
    iu, ju = np.triu_indices(10, 1)
    worst_overlap = worst_wall = 0.0
    robot_contacts = wall_contacts = 0
    for k in range(3000):
        sim.step(seek(sim, TARGETS[(k // 300) % len(TARGETS)], rng))
        x = sim.position
        assert np.isfinite(x).all() and np.isfinite(sim.velocity).all(), f"step {k}"
        assert np.isfinite(sim.angle).all() and np.isfinite(sim.angular_velocity).all()
        worst_wall = max(worst_wall, np.max(R - x), np.max(x - (ARENA - R)))
        gaps = np.linalg.norm(x[:, iu] - x[:, ju], axis=-1)
        worst_overlap = max(worst_overlap, 2 * R - gaps.min())
        robot_contacts += int(sim.robot_contacts.sum())
        wall_contacts += int(sim.wall_contacts.sum())
    assert worst_overlap < LIMIT, f"robot overlap {worst_overlap * 1e3:.3f} mm"
    assert worst_wall < LIMIT, f"wall penetration {worst_wall * 1e3:.3f} mm"
    assert robot_contacts > 1000 and wall_contacts > 1000  # the jams really happened
    assert np.linalg.norm(sim.velocity, axis=-1).max() < 3 * RobotParams().max_speed


def test_head_on_robots_stop_and_count_one_contact_each():
    sim = BatchedSim(1, {"n_robots": 2, "max_cycles": 10**6}, seed=0)
    sim.reset()
    sim.set_poses(0, [[0.8, 0.75], [1.2, 0.75]], [0.0, np.pi])
    for _ in range(60):  # 3 s at full speed: they meet after about 1.3 s
        res = sim.step([[1.0, 0.0], [1.0, 0.0]])
    gap = np.linalg.norm(sim.position[0, 0] - sim.position[0, 1])
    assert 2 * R - LIMIT < gap < 2 * R + 1e-4
    np.testing.assert_allclose(sim.position[0, :, 1], 0.75, atol=1e-9)
    assert np.abs(sim.velocity).max() < 1e-6
    assert sim.robot_contacts.tolist() == [1, 1] and sim.wall_contacts.tolist() == [0, 0]
    assert res.terms["collision"].tolist() == [-1.0, -1.0]


def test_corner_counts_two_walls_and_wall_slides():
    sim = BatchedSim(1, {"n_robots": 1, "max_cycles": 10**6}, seed=0)
    sim.reset()
    sim.set_poses(0, [[0.2, 0.1]], [-3 * np.pi / 4])  # towards the lower-left corner
    for _ in range(80):
        sim.step([[1.0, 0.0]])
    np.testing.assert_allclose(sim.position[0, 0], [R, R], atol=1e-9)
    assert sim.wall_contacts.tolist() == [2] and sim.robot_contacts.tolist() == [0]
    sim.set_poses(0, [[1.0, 0.1]], [-np.pi / 4])  # 45 degrees into the bottom wall: slides right
    x0 = sim.position[0, 0, 0]
    for _ in range(40):
        sim.step([[1.0, 0.0]])
    assert sim.position[0, 0, 1] == pytest.approx(R, abs=1e-9)
    assert sim.position[0, 0, 0] > x0 + 0.1
    assert sim.wall_contacts.tolist() == [1]


# ------------------------------------------------------------------- vs the pymunk env


@pytest.mark.parametrize("poses, headings, motion", [
    ([[0.8, 0.75], [0.9, 0.75]], [0.0, 0.0], [[1.0, 0.0], [0.0, 0.0]]),  # pushes another
    ([[0.8, 0.75], [1.0, 0.77]], [0.0, 0.0], [[1.0, 0.0], [0.0, 0.0]]),  # glancing blow
    ([[0.8, 0.75], [1.0, 0.81]], [0.0, 0.0], [[1.0, 0.0], [0.0, 0.0]]),
    ([[1.0, 0.1], [0.3, 0.75]], [-np.pi / 4, 0.0], [[1.0, 0.0], [0.0, 0.0]]),  # wall slide
    ([[0.2, 0.1], [0.3, 0.75]], [-2.5, 0.0], [[1.0, 0.3], [0.0, 0.0]]),  # turning at a wall
    ([[0.2, 0.1], [0.3, 0.75]], [-3 * np.pi / 4, 0.0], [[1.0, 0.0], [0.0, 0.0]]),  # corner
])
def test_contacts_stay_close_to_the_pymunk_world(poses, headings, motion):
    """Not the same solver (pymunk: 0.5 mm slop, joints and contacts solved together, friction
    torques), so a tolerance: measured at most 0.25 mm after 3 s of contact, 1.35 mm where a
    robot drives almost straight into a wall while turning (pymunk's drive presses harder, so
    its friction holds the robot longer)."""
    p = RobotParams()
    world = physics.World(p, n_slots=2)
    world.add(np.arange(2), np.array(poses), np.array(headings))
    sim = BatchedSim(1, {"n_robots": 2, "max_cycles": 10**6}, seed=0)
    sim.reset()
    sim.set_poses(0, poses, headings)
    commands = np.array(motion) * [p.max_speed, p.max_omega]
    touched = 0
    for _ in range(60):
        world.step(commands)
        sim.step(motion)
        touched += int(sim.robot_contacts.sum() + sim.wall_contacts.sum())
    st = world.state()
    assert touched > 0
    np.testing.assert_allclose(sim.position[0], st.position, atol=2e-3)
    np.testing.assert_allclose(sim.velocity[0], st.velocity, atol=2e-3)
    assert sim.robot_contacts.tolist() == st.robot_contacts.tolist()
    assert sim.wall_contacts.tolist() == st.wall_contacts.tolist()
    world.close()


def forced_admission_env(cfg: dict, seed: int, pos: np.ndarray, head: np.ndarray):
    """The parallel env with robots at `pos`, `head` and every robot admitted to curve 0.

    The admission protocol is bypassed by writing the message bus's state: the batched form
    has every robot admitted, and this gives the env the same situation.
    """
    env = curve_env.parallel_env(**cfg)
    env.reset(seed=seed)
    slots = np.arange(len(pos))
    env._world.remove(slots)
    env._world.add(slots, pos, head)
    env._pipe.hinted[:] = False
    env._bus.assigned[:] = 0
    return env


POSES = np.array([[0.55, 0.45], [1.0, 0.4], [1.45, 0.45], [0.75, 1.0], [1.25, 1.05]])
HEADINGS = np.array([0.3, 2.0, -1.0, 3.0, -2.5])


@pytest.mark.parametrize("curve", ["circle", "station_loop"])
def test_contact_free_motion_observations_and_rewards_match_the_env(curve):
    cfg = {"curves": [curve], "n_robots": len(POSES)}
    env = forced_admission_env(cfg, 3, POSES, HEADINGS)
    vec = BatchedCurveVecEnv(cfg, n_arenas=1, seed=3)
    vec.reset()
    vec.sim.set_poses(0, POSES, HEADINGS)
    motion = ObsTransform.for_env(env, "motion")
    rng = np.random.default_rng(1)
    worst = {"position": 0.0, "velocity": 0.0, "obs": 0.0, "motion": 0.0, "terms": 0.0}
    neighbours = 0
    for _ in range(150):  # full wheel speeds, reversals every step: the drive limits bind
        act = np.stack([rng.choice([-1.0, 1.0], 5), rng.choice([-1.0, 0.0, 0.0, 1.0], 5)], 1)
        act = act.astype(np.float32)
        obs, rew, _, _, infos = env.step({a: env.encode_action(act[i])
                                          for i, a in enumerate(env.agents)})
        mobs, mrew, dones, _ = vec.step(act)
        st = env._world.state()
        assert st.robot_contacts.sum() + st.wall_contacts.sum() == 0  # precondition
        assert vec.sim.robot_contacts.sum() + vec.sim.wall_contacts.sum() == 0
        full = np.stack([obs[a] for a in env.agents])
        terms = np.array([[infos[a][k] for k in REWARD_INFO_KEYS] for a in env.agents])
        mine = np.stack([vec.last_terms[k] for k in rewards.TERMS], axis=1)
        worst["position"] = max(worst["position"], np.abs(st.position - vec.sim.position[0]).max())
        worst["velocity"] = max(worst["velocity"], np.abs(st.velocity - vec.sim.velocity[0]).max())
        worst["obs"] = max(worst["obs"], np.abs(full - vec.sim.observations()).max())
        worst["motion"] = max(worst["motion"], np.abs(motion(full) - mobs).max())
        worst["terms"] = max(worst["terms"], np.abs(terms - mine).max())
        np.testing.assert_allclose(mrew, [rew[a] for a in env.agents], rtol=1e-6, atol=1e-6)
        assert not dones.any()
        neighbours += int(env.layout.neighbours(full)[:, :, 0].sum())
    assert neighbours > 0  # the neighbour fields were exercised
    assert worst["position"] <= POSITION_TOL and worst["velocity"] <= POSITION_TOL, worst
    assert worst["obs"] <= OBS_TOL and worst["motion"] <= OBS_TOL, worst
    assert worst["terms"] <= 1e-9, worst
    env.close()


@pytest.mark.parametrize("curve", ["warehouse_loop", "polyline_loop", "flower"])
def test_projection_ring_and_neighbours_match_the_modules(curve):
    sim = BatchedSim(3, {"curves": [curve], "n_robots": 8, "max_cycles": 10**6}, seed=2)
    sim.reset()
    c = sim.curves[0]
    rng = np.random.default_rng(0)
    for _ in range(60):
        sim.step(rng.uniform(-1, 1, (24, 2)))
    pos = sim.position.reshape(-1, 2)
    proj = c.project(pos)  # global and exact
    np.testing.assert_allclose(sim.u, proj.u, atol=1e-9)
    np.testing.assert_allclose(sim.curve_distance[:, 0], proj.distance, atol=1e-12)
    np.testing.assert_allclose(sim.curve_point[:, 0], proj.point, atol=1e-9)
    np.testing.assert_allclose(sim.tangent, proj.tangent, atol=1e-9)
    curv, preview = c.curvature_and_points(sim.u, np.asarray(sim.cfg.preview_distances))
    np.testing.assert_allclose(sim.curvature, curv, atol=1e-9)
    np.testing.assert_allclose(sim.preview, preview, atol=1e-9)
    np.testing.assert_allclose(sim.desired_speed, sim.cfg.desired_speed * c.speed_scale(sim.u),
                               rtol=1e-12)
    for b in range(3):
        rows = slice(b * 8, (b + 1) * 8)
        ring = curve_env.neighbours.ring(np.zeros(8, dtype=np.int64), sim.u[rows],
                                         np.ones(8, dtype=bool), np.array([c.length]))
        np.testing.assert_array_equal(sim.ring_uid[rows], np.stack([ring.ahead, ring.behind], 1))
        np.testing.assert_array_equal(sim.ring_gap[rows],
                                      np.stack([ring.gap_ahead, ring.gap_behind], 1))
        if np.unique(sim.u[rows]).size == 8:  # robots projecting onto one corner share u
            assert sim.ring_gap[rows, 0].sum() == pytest.approx(c.length)
        idx, _ = curve_env.neighbours.nearest(sim.position[b], sim.cfg.n_neighbours,
                                              sim.cfg.sensing_radius)
        np.testing.assert_array_equal(sim.neighbour_rows[rows], np.where(idx >= 0, idx + b * 8, -1))


def test_arena_curves_assign_one_curve_per_arena():
    sim = BatchedSim(3, {"n_robots": 5}, seed=0, arena_curves=["circle", "peanut"])
    sim.reset()
    sim.step(np.zeros((15, 2)))
    assert [c.name for c in sim.curves] == ["circle", "peanut"]
    for b, c in enumerate((sim.curves[0], sim.curves[1], sim.curves[0])):
        rows = slice(b * 5, (b + 1) * 5)
        proj = c.project(sim.position[b])
        np.testing.assert_allclose(sim.curve_distance[rows, 0], proj.distance, atol=1e-12)
        assert sim.observations()[rows, sim.layout["spacing"]].ravel() == pytest.approx(
            sim.spacings[b % 2], rel=1e-6)


def test_spawn_is_the_envs():
    cfg = {"curves": ["circle"], "n_robots": 10}
    env = curve_env.parallel_env(**cfg)
    sim = BatchedSim(3, cfg, seed=0)
    sim.reset(seeds=[5, 6, 7])
    for b, seed in enumerate((5, 6, 7)):
        env.reset(seed=seed)
        st = env._world.state()
        np.testing.assert_array_equal(st.position, sim.position[b])
        np.testing.assert_array_equal(st.heading, sim.heading[b * 10:(b + 1) * 10])
    env.close()


def test_observation_space_is_curve_vec_envs():
    cfg = {"curves": ["ellipse"], "n_robots": 6, "n_neighbours": 4}
    ref = CurveVecEnv(cfg, n_envs=1, seed=0)
    vec = BatchedCurveVecEnv(cfg, n_arenas=2, seed=0)
    assert vec.observation_space == ref.observation_space
    assert vec.action_space.shape == (2,) and vec.num_envs == 12
    obs = vec.reset()
    assert obs.dtype == np.float32 and obs.shape == (12, vec.observation_space.shape[0])
    assert vec.observation_space.contains(obs[0])
    ref.close()


# ---------------------------------------------------------------- episodes, determinism


def test_arenas_are_independent():
    cfg = {"n_robots": 8, "max_cycles": 40}
    many = BatchedSim(3, cfg, seed=10)
    many.reset()
    single = [BatchedSim(1, cfg, seed=10 + b) for b in range(3)]
    for s in single:
        s.reset()
    rng = np.random.default_rng(0)
    for _ in range(100):  # two truncations
        act = rng.uniform(-1, 1, (3, 8, 2))
        res = many.step(act)
        for b, s in enumerate(single):
            one = s.step(act[b])
            np.testing.assert_array_equal(one.obs, res.obs[b * 8:(b + 1) * 8])
            np.testing.assert_array_equal(one.reward, res.reward[b * 8:(b + 1) * 8])
            np.testing.assert_array_equal(s.position[0], many.position[b])


def test_deterministic_and_seeded():
    def run(seed):
        sim = BatchedSim(4, {"n_robots": 10, "max_cycles": 50}, seed=seed)
        out = [sim.reset()]
        rng = np.random.default_rng(1)
        for k in range(120):
            res = sim.step(seek(sim, TARGETS[(k // 30) % len(TARGETS)], rng))
            out += [res.obs, res.reward, sim.position.copy(), sim.velocity.copy(),
                    sim.robot_contacts.copy()]
        return out

    a, b, c = run(0), run(0), run(1)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0])


def test_vec_env_truncation():
    cfg = {"n_robots": 4, "max_cycles": 5}
    vec = BatchedCurveVecEnv(cfg, n_arenas=2, seed=0)
    obs = vec.reset()
    total = np.zeros(8)
    for k in range(5):
        obs, rew, dones, infos = vec.step(np.zeros((8, 2), dtype=np.float32))
        assert rew.dtype == np.float32 and dones.dtype == bool and len(infos) == 8
        total += rew
        assert dones.all() == (k == 4) and dones.any() == (k == 4)
    for i, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True
        assert info["episode"]["l"] == 5
        assert info["episode"]["r"] == pytest.approx(total[i], rel=1e-5)
        term = info["terminal_observation"]
        assert term.shape == obs[i].shape and not np.array_equal(term, obs[i])
    np.testing.assert_array_equal(obs, vec.transform(vec.sim.observations()))
    assert (vec.sim.cycle == 0).all()
    _, _, dones, infos = vec.step(np.zeros((8, 2), dtype=np.float32))
    assert not dones.any() and infos == [{}] * 8


def test_vec_env_seed_reaches_the_arenas():
    cfg = {"n_robots": 3}
    vec = BatchedCurveVecEnv(cfg, n_arenas=2, seed=None)
    vec.seed(7)
    first = vec.reset()
    vec.seed(7)
    np.testing.assert_array_equal(vec.reset(), first)
    sim = BatchedSim(2, cfg)
    sim.reset(seeds=[7, 10])  # VecEnv.seed gives index i the seed 7 + i; arena b is i = 3 b
    np.testing.assert_array_equal(vec.transform(sim.observations()), first)


# ---------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("kwargs, match", [
    ({"n_arenas": 0}, "n_arenas"),
    ({"n_arenas": 2.5}, "n_arenas"),
    ({"n_arenas": True}, "n_arenas"),
    ({"env_config": {"n_robots": 14}}, "capacity"),  # the circle takes 13
    ({"env_config": {"n_robots": 33}}, "n_robots"),
    ({"env_config": {"n_robots": 0}}, "n_robots"),
    ({"env_config": {"curves": ["circle", "ellipse"]}}, "one curve"),
    ({"env_config": {"schedule": [{"t": 1.0, "add": 1}]}}, "schedule"),
    ({"env_config": {"actuation": "holonomic"}}, "actuation"),
    ({"env_config": {"n_robots": 4, "max_robots": 6}}, "max_robots"),
    ({"env_config": {"bogus": 1}}, "unknown"),
    ({"seed": -1}, "seed"),
    ({"arena_curves": []}, "arena_curves"),
])
def test_bad_construction_raises(kwargs, match):
    kw = {"n_arenas": 1, "env_config": {}} | kwargs
    with pytest.raises(ValueError, match=match):
        BatchedSim(kw.pop("n_arenas"), kw.pop("env_config"), **kw)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises_naming_the_robot(bad):
    sim = BatchedSim(2, {"n_robots": 3}, seed=0)
    sim.reset()
    act = np.zeros((2, 3, 2))
    act[1, 2, 0] = bad
    before = sim.position.copy()
    with pytest.raises(ValueError, match="arena 1, robot 2"):
        sim.step(act)
    np.testing.assert_array_equal(sim.position, before)


@pytest.mark.parametrize("act", [np.zeros((6, 3)), np.zeros(12), np.zeros((3, 2, 2)),
                                 np.array([["a", "b"]] * 6)])
def test_bad_action_shape_or_type_raises(act):
    sim = BatchedSim(2, {"n_robots": 3}, seed=0)
    sim.reset()
    with pytest.raises(ValueError, match="actions"):
        sim.step(act)


def test_other_misuse_raises():
    sim = BatchedSim(2, {"n_robots": 3}, seed=0)
    with pytest.raises(ValueError, match="reset"):
        sim.step(np.zeros((6, 2)))
    with pytest.raises(ValueError, match="seeds"):
        sim.reset(seeds=[1])
    sim.reset()
    with pytest.raises(ValueError, match="overlap"):
        sim.set_poses(0, [[1.0, 1.0], [1.01, 1.0], [0.5, 0.5]], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="inside"):
        sim.set_poses(0, [[0.01, 1.0], [1.5, 1.0], [0.5, 0.5]], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="arena"):
        sim.set_poses(2, [[0.5, 1.0], [1.5, 1.0], [0.5, 0.5]], [0.0, 0.0, 0.0])
    vec = BatchedCurveVecEnv({"n_robots": 3}, n_arenas=2)
    vec.reset()
    with pytest.raises(ValueError, match="shape"):
        vec.step(np.zeros((5, 2)))


# ------------------------------------------------------------------------------- SB3


def test_ppo_learns_a_few_thousand_steps():
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecCheckNan

    torch.set_num_threads(1)
    vec = VecCheckNan(BatchedCurveVecEnv({"n_robots": 4, "max_cycles": 40}, n_arenas=4, seed=0),
                      raise_exception=True)
    model = PPO("MlpPolicy", vec, n_steps=32, batch_size=128, n_epochs=2, seed=0, device="cpu")
    model.learn(3000)
    assert model.num_timesteps >= 3000
    assert len(model.ep_info_buffer) > 0 and model.ep_info_buffer[-1]["l"] == 40
    actions, _ = model.predict(vec.reset(), deterministic=True)
    assert actions.shape == (16, 2) and np.all(np.abs(actions) <= 1.0)
    real = CurveVecEnv({"n_robots": 4, "max_cycles": 40}, n_envs=1, seed=0)  # pymunk, comms
    obs = real.reset()
    for _ in range(5):  # the batched policy drives the real env's robots as it is
        obs, _, _, _ = real.step(model.predict(obs, deterministic=True)[0])
    real.close()
