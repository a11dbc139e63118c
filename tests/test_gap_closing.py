"""Gap closing (`Preset.chase_speed`, beyond the paper; on in the e-puck preset): the law, what starts
it (a leg that ends at a second gap out of reach), its two implementations, and what it does to
a ring left with two gaps out of the radio's reach."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from baselines import ReferencePolicy
from baselines import controller as law
from baselines.admission import TRACK
from baselines.presets import Preset, get
from benchmarks.admission import SCHEDULE, TWO_CURVES
from curve_env.env import CurveTrackingEnv
from curve_env.spaces import MsgType
from tests.test_baselines import msg, proto, view

torch.set_num_threads(1)
CHASE = 0.04  # [m/s]


def test_gap_closing_chases_out_of_reach_follows_in_reach_and_leaves_full_rings_alone():
    u_d = np.full(6, 0.3)
    gap = np.array([0.7, 0.4, 0.3, 0.31, 0.7, 0.7])
    in_reach = np.array([False, True, True, True, False, False])
    has_ahead = np.array([True, True, True, True, False, True])
    active = np.array([True, True, True, True, True, False])
    level = np.array([0.5, 1.0, 1.0, 1.0, 1.0, 1.0])
    speed = law.gap_closing(CHASE, level, u_d, gap, has_ahead, in_reach, active)
    assert speed[0] == CHASE * 0.5  # a chain head: its level of chase_speed
    slack = 0.4 - law.CHASE_MARGIN * 0.3
    assert speed[1] == min(law.CHASE_GAIN * slack, law.CHASE_FOLLOW * CHASE)  # a follower
    assert speed[2] == 0.0 and speed[3] == 0.0  # gaps of u_d (a full ring) and within the margin
    assert speed[4] == 0.0 and speed[5] == 0.0  # nobody ahead; not tracking
    # a follower far behind (in reach by its sensors) is capped above every head's speed
    far = law.gap_closing(CHASE, np.ones(1), np.full(1, 0.3), np.array([0.9]), np.ones(1, bool),
                          np.ones(1, bool), np.ones(1, bool))
    assert far[0] == law.CHASE_FOLLOW * CHASE > CHASE


def _leg_started(wide: float):
    """Robots j = 5, i and a third (N = 5), j asked by 9 with its gap ahead `wide` [m] out of
    reach: j has sent its leg behind, to 2, looking for 1."""
    j, i, other = proto(), proto(), proto()
    for p in (j, i, other):
        p.capacities = (5, 5)
    d = j.step(view(uid=5, ring=(1, 2), gaps=(wide, 0.25),
                    inbox=[(MsgType.REQUEST, 9, 9, -1, 0, 0)]), 0.0)
    assert msg(d) == (MsgType.RING, 2, 9, 1, False, True)
    return j, i, other


def test_only_a_leg_that_ends_at_a_second_gap_starts_gap_closing():
    """`RobotProtocol.chase_at`: a leg that ends elsewhere than at the robot it looked for (a
    second gap out of reach) marks its end robot, each robot on its way back and j; a leg that
    finds its robot marks nobody (its ring is one chain, which a leg counts), nor does passing a
    leg's token on its way out; a robot with neither ring neighbour in reach marks itself."""
    wide = 0.8
    j, i, end = _leg_started(wide)
    i.step(view(uid=2, ring=(5, 4), inbox=[(MsgType.RING, 5, 9, 1, 0, 1)]), 0.05)
    assert (j.chase_at, i.chase_at) == (-1e9, -1e9)  # out: nothing proved yet
    d = end.step(view(uid=4, ring=(2, 7), gaps=(0.25, wide),
                      inbox=[(MsgType.RING, 2, 9, 1, 0, 1)]), 0.1)
    assert msg(d) == (MsgType.RING, 2, 9, 1, True, False) and end.chase_at == 0.1
    d = i.step(view(uid=2, ring=(5, 4), inbox=[(MsgType.RING, 4, 9, 1, 1, 0)]), 0.15)
    assert msg(d) == (MsgType.RING, 5, 9, 2, True, False) and i.chase_at == 0.15
    d = j.step(view(uid=5, ring=(1, 2), gaps=(wide, 0.25), inbox=[(MsgType.RING, 2, 9, 2, 1, 0)]),
               0.2)
    assert msg(d) == (MsgType.REPLY, 9, 9, 5, False, True) and j.chase_at == 0.2  # busy
    # the same chain, but the leg ends at the robot it looks for: nobody marked
    j, i, x = _leg_started(wide)
    i.step(view(uid=2, ring=(5, 1), inbox=[(MsgType.RING, 5, 9, 1, 0, 1)]), 0.05)
    x.step(view(uid=1, ring=(2, 5), gaps=(0.25, wide), inbox=[(MsgType.RING, 2, 9, 1, 0, 1)]), 0.1)
    i.step(view(uid=2, ring=(5, 1), inbox=[(MsgType.RING, 1, 9, 1, 1, 1)]), 0.15)
    d = j.step(view(uid=5, ring=(1, 2), gaps=(wide, 0.25), inbox=[(MsgType.RING, 2, 9, 2, 1, 1)]),
               0.2)
    assert msg(d) == (MsgType.REPLY, 9, 9, 5, True, True)
    assert (j.chase_at, i.chase_at, x.chase_at) == (-1e9, -1e9, -1e9)
    lone = proto()
    lone.capacities = (5, 5)
    d = lone.step(view(uid=3, ring=(1, 2), gaps=(wide, wide),
                       inbox=[(MsgType.REQUEST, 9, 9, -1, 0, 0)]), 0.3)
    assert msg(d)[:2] == (MsgType.REPLY, 9) and lone.chase_at == 0.3


def test_gap_closing_moves_only_robots_that_learned_of_two_gaps():
    """`ReferencePolicy.motion`: with chase_speed > 0 a chain head out of reach of its robot
    ahead gets the paper's law unless its row is `chasing`; then it runs faster along the
    curve."""
    env = CurveTrackingEnv(curves="circle", n_robots=1, protocol="safe")
    chase = ReferencePolicy(env, get("epuck", protocol="safe", chase_speed=CHASE), fast=False)
    paper = ReferencePolicy(env, get("epuck", protocol="safe", chase_speed=0.0), fast=False)
    L = chase.layout
    obs = np.zeros((2, L.size))
    obs[:, L["curve_tangent"]] = [1.0, 0.0]
    obs[:, L["spacing"]] = 0.3
    obs[:, L["ring_gap"]] = [0.9, 0.3]  # the robot ahead out of the radio's reach
    obs[:, L["ring_uid"]] = [1.0, 2.0]
    obs[:, L["status"]] = [1.0, 0.0, 0.0, 0.0]  # admitted to curve 0
    modes, targets = np.array([TRACK, TRACK]), np.zeros(2, dtype=np.int64)
    base = paper.motion(obs, modes, targets)
    np.testing.assert_array_equal(chase.motion(obs, modes, targets), base)
    np.testing.assert_array_equal(
        chase.motion(obs, modes, targets, chasing=np.zeros(2, bool)), base)
    cmd = chase.motion(obs, modes, targets, chasing=np.array([True, False]))
    np.testing.assert_array_equal(cmd[1], base[1])
    assert cmd[0, 0] > base[0, 0]  # faster forward: it chases


@pytest.mark.parametrize("bad", [-0.01, float("nan"), float("inf"), True])
def test_chase_speed_must_be_a_finite_number_at_least_zero(bad):
    with pytest.raises(ValueError, match="chase_speed"):
        Preset(name="x", chase_speed=bad)


def _two_circles(seed: int, seconds: float = 120.0):
    env = CurveTrackingEnv(curves=TWO_CURVES, n_robots=12, schedule=SCHEDULE,
                           max_cycles=round(seconds / 0.05), protocol="safe", referee=False)
    obs, _ = env.reset(seed=seed)
    return env, obs


def test_the_compiled_and_the_per_robot_paths_close_gaps_alike():
    """Bitwise the same actions from both paths for 400 steps with joins and leaves, and the
    rule acts: a third env driven without it ends elsewhere."""
    envs = [_two_circles(1000)[0] for _ in range(3)]
    obs = [e.reset(seed=1000)[0] for e in envs]
    preset = get("epuck", protocol="safe", chase_speed=CHASE)
    policies = (ReferencePolicy(envs[0], preset), ReferencePolicy(envs[1], preset, fast=False),
                ReferencePolicy(envs[2], get("epuck", protocol="safe", chase_speed=0.0)))
    for p in policies:
        p.reset()
    for _ in range(400):
        a, b, c = (p(o) for p, o in zip(policies, obs))
        assert a.keys() == b.keys()
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])
        obs = [e.step(x)[0] for e, x in zip(envs, (a, b, c))]
    assert not np.array_equal(envs[0].record.position, envs[2].record.position)


def _ending(chase: float, seed: int):
    env, obs = _two_circles(seed)
    policy = ReferencePolicy(env, get("epuck", protocol="safe", chase_speed=chase))
    policy.reset()
    while env.agents:
        obs, *_ = env.step(policy(obs))
    bus, slots = env._bus, env.record.slots
    undecided = int(((bus.assigned[slots] < 0) & ~bus.refused[slots].all(axis=1)).sum())
    return bus.counts().tolist(), undecided, env.capacities.tolist()


def test_gap_closing_fills_a_ring_left_with_two_gaps_out_of_reach():
    """Seed 1000 of the radio table's scenario at the env's 0.5 m (`benchmarks.admission`):
    with the paper's law curve 0 ends at 4 of its 5 (arc gaps 0.7 and 0.58 m: two robots out of
    reach of their robot ahead, a ring no safe rule counts) with robots waiting beside it; with
    gap closing its chains merge and it fills. Never above N either way (referee off)."""
    counts, undecided, caps = _ending(0.0, 1000)
    assert counts[0] < caps[0] and undecided > 0
    counts_c, undecided_c, _ = _ending(CHASE, 1000)
    assert counts_c == caps and undecided_c < undecided
    assert all(c <= n for c, n in zip(counts + counts_c, caps + caps))


def test_the_batched_env_closes_gaps_as_each_single_env():
    """The reference on 2 arenas of the batched env (disc physics) with gap closing gives each
    arena the actions it gives that arena's single env, step by step through the joins and
    leaves (the window of the level runs on each arena's own clock); the rule acts (arena 0's
    single env driven without it ends elsewhere)."""
    import curve_env

    cfg = dict(curves=TWO_CURVES, n_robots=12, schedule=SCHEDULE, max_cycles=900,
               protocol="safe", referee=False, physics="disc")
    preset = get("epuck", protocol="safe", chase_speed=CHASE)
    benv = curve_env.batched_env(2, **cfg)
    policy = ReferencePolicy(benv, preset)
    obs, _ = benv.reset(options={"arena_seeds": [1000, 1001]})
    singles = []
    for seed in (1000, 1001):
        env = CurveTrackingEnv(**cfg)
        singles.append([env, ReferencePolicy(env, preset), env.reset(seed=seed)[0]])
    plain_env = CurveTrackingEnv(**cfg)
    plain = ReferencePolicy(plain_env, get("epuck", protocol="safe", chase_speed=0.0))
    plain_obs = plain_env.reset(seed=1000)[0]
    for t in range(900):
        actions = policy(obs)
        plain_obs = plain_env.step(plain(plain_obs))[0]
        for b, single in enumerate(singles):
            env, single_policy, env_obs = single
            act = single_policy(env_obs)
            for a, row in act.items():
                assert row.tobytes() == actions[b, int(a[6:])].tobytes(), (t, b, a)
            single[2] = env.step(act)[0]
        obs, *_ = benv.step(actions)
    assert not np.array_equal(singles[0][0].record.position, plain_env.record.position)
