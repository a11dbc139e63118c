"""Tests of training.batched_vec_env: CurveVecEnv's meaning per (arena, slot), episode ends, seeds."""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")

from tests.test_batched_env import SCHEDULE, STAGGERED, TWO_CURVES
from training.batched_vec_env import DEFAULT_PHYSICS, BatchedCurveVecEnv
from training.vec_env import AdapterOptions, CurveVecEnv

torch.set_num_threads(1)

SCHEDULED = {"curves": TWO_CURVES, "n_robots": 6, "max_robots": 9, "schedule": SCHEDULE,
             "max_cycles": 260, "protocol": "paper"}
"""two curves, joins, random leaves and leaves by name (tests/test_batched_env.py)"""


def comparable(info: dict) -> dict:
    """`info` with arrays as bytes and the episode's wall-clock time left out."""
    out = dict(info)
    if "terminal_observation" in out:
        out["terminal_observation"] = out["terminal_observation"].tobytes()
    if "episode" in out:
        out["episode"] = {k: v for k, v in out["episode"].items() if k != "t"}
    return out


def policy_actions(rng: np.random.Generator, n: int, dim: int) -> np.ndarray:
    return rng.uniform(-1, 1, (n, dim)).astype(np.float32)


# ------------------------------------------------------------------- vs CurveVecEnv


RESIDUAL = AdapterOptions(residual=True, residual_scale=0.3)
AT_THE_END = [{"t": 1.0, "add": 1, "remove": 1}, {"t": 2.0, "add": 2, "remove": ["robot_1"]}]
"""joins and leaves in one step, the last ones at the time limit (40 steps of 0.05 s)"""


@pytest.mark.parametrize("config, options", [
    ({"physics": "disc"}, RESIDUAL),
    ({"physics": "disc"}, AdapterOptions(leave_as_truncation=True)),
    ({"physics": "disc"}, AdapterOptions(learn_comms=True, obs_mode="full")),
    ({"physics": "disc"}, AdapterOptions(comms="none")),
    ({"physics": "disc", "actuation": "holonomic", "infos": "light"}, RESIDUAL),
    ({"physics": "pymunk"}, RESIDUAL),
    ({"physics": "disc", "max_cycles": 40, "schedule": AT_THE_END}, RESIDUAL),
], ids=["residual", "leave_as_truncation", "learn_comms", "silent", "holonomic_light", "pymunk",
        "events_at_the_end"])
def test_first_episodes_are_curve_vec_envs_copies(config, options):
    """Arena b and CurveVecEnv's copy b, both seeded 5 + b and given the same policy actions,
    return the same observations, rewards, dones and infos at every index and step of the
    first episode (joins, leaves, two curves, admission messages), and at its last step the
    next episode's first observations (both continue the generator of the first)."""
    cfg = {**SCHEDULED, **config}
    ref = CurveVecEnv(cfg, n_envs=2, seed=5, options=options)
    vec = BatchedCurveVecEnv(cfg, n_arenas=2, seed=5, options=options)
    assert vec.num_envs == ref.num_envs == 18
    assert vec.observation_space == ref.observation_space
    assert vec.action_space == ref.action_space
    np.testing.assert_array_equal(vec.reset(), ref.reset())
    rng = np.random.default_rng(0)
    joined = left = admitted = 0
    for k in range(cfg["max_cycles"]):
        act = policy_actions(rng, vec.num_envs, vec.action_space.shape[0])
        obs_a, rew_a, done_a, info_a = ref.step(act)
        obs_b, rew_b, done_b, info_b = vec.step(act)
        np.testing.assert_array_equal(obs_b, obs_a)
        np.testing.assert_array_equal(vec.active, ref.active)
        np.testing.assert_array_equal(rew_b, rew_a)
        np.testing.assert_array_equal(done_b, done_a)
        assert [comparable(i) for i in info_b] == [comparable(i) for i in info_a], k
        if k == cfg["max_cycles"] - 2:  # the copies' counters restart with their episodes
            sent = sum(e.message_counters.sent for e in ref.envs)
            assert vec.env.message_counters.sent == sent
        joined += sum(bool(i.get("joined")) for i in info_b)
        admitted = max(admitted, sum(i.get("assigned", -1) >= 0 for i in info_b))
        left += sum(d and not i.get("joined") and k < cfg["max_cycles"] - 1
                    for d, i in zip(done_b, info_b))
    assert done_b.all()  # the time limit ends every index's stretch
    if cfg["schedule"] is SCHEDULE:  # its joins and leaves in both arenas
        assert joined == 2 * 3 and left == 2 * 4
        assert all(i["TimeLimit.truncated"] for i in info_b)
    else:  # the last step's leaver ends by termination, its joiners' empty stretches end
        assert sum(not i["TimeLimit.truncated"] for i in info_b) == 2 * 3
    if options.comms == "reference" and not options.learn_comms:
        assert sent > 0
        assert admitted > 0 or cfg.get("infos") == "light"  # robots got admitted to curves
    ref.close()
    vec.close()


# ------------------------------------------------------------------------ episode ends


def test_time_limit_ends_every_robot_and_starts_the_next_episodes():
    vec = BatchedCurveVecEnv({"n_robots": 4, "max_cycles": 5}, n_arenas=2, seed=0)
    vec.reset()
    seeds = vec.env.arena_seeds.copy()
    total = np.zeros(8)
    for k in range(5):
        obs, rew, dones, infos = vec.step(np.zeros((8, 2), dtype=np.float32))
        assert rew.dtype == np.float32 and dones.dtype == bool and len(infos) == 8
        total += rew
        assert dones.all() == (k == 4) and dones.any() == (k == 4)
    for i, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True and info["active"] is True
        assert info["episode"]["l"] == 5
        assert info["episode"]["r"] == pytest.approx(total[i], rel=1e-5)
        assert not np.array_equal(info["terminal_observation"], obs[i])
    assert (vec.env.episodes == 2).all() and (vec.env.arena_seeds == seeds).all()
    first = vec.transform(curve_env_obs(vec))
    np.testing.assert_array_equal(obs, first)  # the next episodes' first observations
    _, _, dones, infos = vec.step(np.zeros((8, 2), dtype=np.float32))
    assert not dones.any()
    assert all(i["active"] and "reward_distance" in i and "episode" not in i for i in infos)


def curve_env_obs(vec: BatchedCurveVecEnv) -> np.ndarray:
    """The batched env's current raw observations (num_envs, D)."""
    return vec._raw.reshape(vec.num_envs, -1)


def test_an_emptied_arena_starts_its_next_episode_at_once():
    """Every robot leaves at 1 s: terminations (not truncations), and in the same step the
    arena's next episode begins (its first observations, active slots), as CurveVecEnv resets
    a copy with no robot left; at 2 s its robots leave again."""
    cfg = {"n_robots": 3, "max_cycles": 40, "schedule": [{"t": 1.0, "remove": 3}]}
    vec = BatchedCurveVecEnv(cfg, n_arenas=2, seed=0)
    vec.reset()
    leave = round(1.0 / vec.env.cfg.control_dt)
    for k in range(1, 2 * leave + 1):
        obs, _rew, dones, infos = vec.step(np.ones((6, 2), dtype=np.float32))
        assert vec.active.all() and obs.any(axis=1).all()
        if k % leave:
            assert not dones.any()
            continue
        assert dones.all() and vec.env.episodes.tolist() == [k // leave + 1] * 2
        assert all(i["TimeLimit.truncated"] is False and i["episode"]["l"] == leave
                   for i in infos)
        assert not any(np.array_equal(i["terminal_observation"], o) for i, o in zip(infos, obs))
    np.testing.assert_array_equal(obs, vec.transform(curve_env_obs(vec)))


@pytest.mark.parametrize("physics", ["disc", "pymunk"])
def test_arenas_are_curve_vec_envs_copies_over_episodes(physics):
    """Arenas whose episodes end at different steps, by their robots all leaving or at the
    time limit (tests/test_batched_env.py `STAGGERED`), under the reference's messages with
    loss and delay: arena b is CurveVecEnv's copy b, index for index and bitwise, over four
    and more episodes each, and so is a second `reset()` without seeds."""
    cfg = {**STAGGERED, "physics": physics}
    ref = CurveVecEnv(cfg, n_envs=3, seed=5)
    vec = BatchedCurveVecEnv(cfg, n_arenas=3, seed=5)
    np.testing.assert_array_equal(vec.reset(), ref.reset())
    rng = np.random.default_rng(1)
    lengths, ends, episodes = set(), [], vec.env.episodes.copy()
    for k in range(90):
        act = policy_actions(rng, vec.num_envs, 2)
        obs_a, rew_a, done_a, info_a = ref.step(act)
        obs_b, rew_b, done_b, info_b = vec.step(act)
        np.testing.assert_array_equal(obs_b, obs_a)
        np.testing.assert_array_equal(rew_b, rew_a)
        np.testing.assert_array_equal(done_b, done_a)
        np.testing.assert_array_equal(vec.active, ref.active)
        assert [comparable(i) for i in info_b] == [comparable(i) for i in info_a], k
        lengths |= {i["episode"]["l"] for i in info_b if "episode" in i}
        ends.append(vec.env.episodes != episodes)
        episodes = vec.env.episodes.copy()
    ends = np.array(ends)
    assert (vec.env.episodes >= 5).all() and ref.episodes_started == 3 + ends.sum()
    assert {10, 20} <= lengths  # robots that left at 0.5 s, robots truncated at 1 s
    assert (ends.any(axis=1) & ~ends.all(axis=1)).any()  # the arenas end at different steps
    assert sum(e.message_counters.sent for e in ref.envs) > 0
    np.testing.assert_array_equal(vec.reset(), ref.reset())
    ref.close()
    vec.close()


# --------------------------------------------------------------------- seeds, physics


def test_seeds_reach_the_arenas_and_episodes_repeat():
    cfg = {"n_robots": 3, "max_robots": 4, "max_cycles": 6}
    vec = BatchedCurveVecEnv(cfg, n_arenas=3, seed=10)
    vec.reset()
    assert vec.env.arena_seeds.tolist() == [10, 11, 12]  # CurveVecEnv's copies' seeds
    vec.seed(7)
    vec.reset()
    assert vec.env.arena_seeds.tolist() == [7, 11, 15]  # index b * S's seed

    def run() -> list[np.ndarray]:
        v = BatchedCurveVecEnv(cfg, n_arenas=3, seed=3)
        out = [v.reset()]
        rng = np.random.default_rng(0)
        for _ in range(14):  # two restarts
            obs, rew, dones, _ = v.step(policy_actions(rng, v.num_envs, 2))
            out += [obs, rew, dones]
        out.append(v.reset())  # a reset without seeds draws them from the VecEnv's generator
        return out

    a, b = run(), run()
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], a[-1])


def test_physics_is_disc_unless_the_config_names_it():
    assert DEFAULT_PHYSICS == "disc"
    assert BatchedCurveVecEnv({"n_robots": 2}).env.cfg.physics == "disc"
    assert BatchedCurveVecEnv({"n_robots": 2, "physics": "pymunk"}).env.cfg.physics == "pymunk"


# ---------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("kwargs, match", [
    ({"n_arenas": 0}, "n_arenas"),
    ({"n_arenas": 2.5}, "n_arenas"),
    ({"seed": -1}, "seed"),
    ({"seed": 1.5}, "seed"),
    ({"env_config": {"obs_mode": "normalized"}}, "obs_mode"),
    ({"env_config": {"bogus": 1}}, "bogus"),
    ({"options": AdapterOptions(comms="radio")}, "comms"),
])
def test_bad_construction_raises_naming_it(kwargs, match):
    kw = {"env_config": {"n_robots": 2}, "n_arenas": 1} | kwargs
    with pytest.raises(ValueError, match=match):
        BatchedCurveVecEnv(**kw)


@pytest.mark.parametrize("act", [np.zeros((5, 2)), np.zeros((6, 9)), np.zeros(12),
                                 np.array([["a", "b"]] * 6)])
def test_bad_actions_raise_naming_them(act):
    vec = BatchedCurveVecEnv({"n_robots": 3}, n_arenas=2)
    vec.reset()
    with pytest.raises(ValueError, match="actions"):
        vec.step(act)


def test_nan_action_of_a_robot_raises_naming_it():
    """(an infinite one is clipped to the bound, as CurveVecEnv's `compose_actions` does)"""
    vec = BatchedCurveVecEnv({"n_robots": 3}, n_arenas=2)
    vec.reset()
    act = np.zeros((6, 2))
    act[5, 0] = np.nan  # arena 1, slot 2
    with pytest.raises(ValueError, match=r"actions\[1, 2\]"):
        vec.step(act)


def test_step_before_reset_raises():
    vec = BatchedCurveVecEnv({"n_robots": 3}, n_arenas=2)
    vec.step_async(np.zeros((6, 2)))
    with pytest.raises(ValueError, match="reset"):
        vec.step_wait()
