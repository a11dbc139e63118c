"""curve_env.batched_env: B arenas of the whole task, each bitwise a `CurveTrackingEnv` episode."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest

import curve_env
from baselines import ReferencePolicy
from baselines import policy as policy_module
from baselines.arenas import ArenaStates
from curve_env.batched_env import BatchedCurveEnv
from curve_env.env import CurveTrackingEnv
from curve_env.scenario import CurveTask
from curve_env.spaces import MSG_B1, MSG_TYPE

TWO_CURVES = [
    {"type": "circle", "name": "left", "center": [0.55, 0.75], "radius": 0.2, "spacing": 0.4},
    {"type": "circle", "name": "right", "center": [1.5, 0.75], "radius": 0.2, "spacing": 0.4},
]
"""two disjoint circles [m] of capacity 3 each"""
SCHEDULE = [{"t": 3.0, "add": 2}, {"t": 6.0, "remove": 2},
            {"t": 9.0, "add": 1, "remove": ["robot_0"]}, {"t": 11.0, "remove": ["robot_7"]}]
"""joins, random leaves and leaves by name"""
ONE_IN_ONE_OUT = [{"t": 4.0, "add": 1}, {"t": 7.0, "remove": 1}]
CONFIGS = {
    "two_curves_schedule": {"curves": TWO_CURVES, "n_robots": 6, "max_robots": 9,
                            "schedule": SCHEDULE, "max_cycles": 260, "protocol": "paper"},
    "safe_protocol": {"curves": ["circle"], "n_robots": 6, "max_robots": 7, "max_cycles": 200,
                      "protocol": "safe", "schedule": ONE_IN_ONE_OUT},
    "holonomic": {"curves": ["circle"], "n_robots": 5, "max_robots": 6, "max_cycles": 200,
                  "actuation": "holonomic", "schedule": ONE_IN_ONE_OUT},
    "lossy_delayed": {"curves": TWO_CURVES, "n_robots": 6, "max_robots": 9, "max_cycles": 200,
                      "message_loss": 0.3, "message_delay": 2, "schedule": SCHEDULE[:2]},
    "disc_two_curves_schedule": {"curves": TWO_CURVES, "n_robots": 6, "max_robots": 9,
                                 "schedule": SCHEDULE, "max_cycles": 260, "protocol": "paper",
                                 "physics": "disc"},
}
"""each run for 3 arenas under the reference policy: every arena's robots exchange ring
messages and get admitted"""


class CrowdedJoins(CurveTask):
    """The paper's task where a joiner finds a clear pose at a step with probability 1/6 only
    (drawn from the arena's generator): joiners wait for different numbers of steps in
    different arenas."""

    def spawn(self, rng, placed, k, region=None):
        if len(placed) and rng.random() < 5 / 6:
            return np.zeros((0, 2))
        return super().spawn(rng, placed, k, region)


STAGGERED = {"curves": ["circle"], "n_robots": 2, "max_robots": 3, "max_cycles": 20,
             "task": CrowdedJoins, "message_loss": 0.2, "message_delay": 1,
             "schedule": [{"t": 0.25, "add": 1}, {"t": 0.5, "remove": 2}]}
"""an episode whose joiner came by 0.5 s keeps one robot to the time limit (20 steps); one whose
joiner still waits then is emptied at 0.5 s (10 steps), so arenas end at different steps"""


def single_envs(cfg: dict, seeds) -> list[tuple[CurveTrackingEnv, ReferencePolicy, dict]]:
    """One reset single env, its reference policy and first observations per seed."""
    out = []
    for s in seeds:
        env = CurveTrackingEnv(**cfg)
        obs, _ = env.reset(seed=int(s))
        policy = ReferencePolicy(env)
        out.append((env, policy, obs))
    return out


def messy(actions: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """`actions` (n, 9) with a random fifth of the rows' message fields (type .. b1) random:
    messages to random uids, most of them malformed, all of them carried by the bus."""
    out = actions.copy()
    rows = rng.random(len(out)) < 0.2
    out[rows, MSG_TYPE:MSG_B1 + 1] = rng.uniform(-1, 1, (rows.sum(), MSG_B1 + 1 - MSG_TYPE))
    return out


def assert_arena_equals(env_out: tuple, benv_out: tuple, b: int, final: bool, keys) -> None:
    """The single env's step (obs, rew, term, trunc, infos dicts) is arena b of the batched
    env's (arrays), bitwise; `final`: the episode's last step (observations in final_obs)."""
    obs, rew, term, trunc, infos = env_out
    bobs, brew, bterm, btrunc, binfos = benv_out
    if final:
        bobs = binfos["final_obs"]
    slots = sorted(int(a.split("_")[1]) for a in obs)
    shown = (binfos["alive"][b] | bterm[b]) if not final else (btrunc[b] | bterm[b])
    assert slots == np.flatnonzero(shown).tolist()
    for a in obs:
        i = int(a.split("_")[1])
        assert obs[a].tobytes() == bobs[b, i].tobytes(), (a, obs[a], bobs[b, i])
        assert rew[a] == brew[b, i] and np.float64(rew[a]).tobytes() == brew[b, i].tobytes()
        assert term[a] == bterm[b, i] and trunc[a] == btrunc[b, i]
        for k in keys:
            assert infos[a][k] == binfos[k][b, i], (a, k)
            assert np.asarray(infos[a][k]).dtype.kind == binfos[k].dtype.kind or k == "left"


def run_both(cfg: dict, n_arenas: int, seed: int, noise: bool, extra_steps: int = 0):
    """Drive `batched_env(n_arenas, **cfg)` and one single env per arena (seeded with the
    arena's seed) with the single envs' reference actions; compare every step. Returns the
    batched env and the single envs."""
    benv = curve_env.batched_env(n_arenas, **cfg)
    bobs, _binfos = benv.reset(seed=seed)
    singles = single_envs(cfg, benv.arena_seeds)
    for b, (env, _, obs) in enumerate(singles):
        for a, o in obs.items():
            assert o.tobytes() == bobs[b, int(a.split("_")[1])].tobytes()
    rng = np.random.default_rng(seed)
    S = benv.n_slots
    for t in range(cfg["max_cycles"]):
        actions = np.full((n_arenas, S, 9), np.nan)  # dead slots' NaN must be ignored
        for b, (env, policy, obs) in enumerate(singles):
            act = policy(obs)
            names = list(act)
            rows = np.array([act[a] for a in names], dtype=np.float64).reshape(-1, 9)
            if noise:
                rows = messy(rows, rng)
            for a, r in zip(names, rows):
                actions[b, int(a.split("_")[1])] = r
            singles[b] = (env, policy, dict(zip(names, rows)))
        bout = benv.step(actions)
        for b, (env, policy, act) in enumerate(singles):
            out = env.step(act)
            assert_arena_equals(out, bout, b, t == cfg["max_cycles"] - 1, env.info_keys)
            singles[b] = (env, policy, out[0])
    return benv, singles, bout


def paired_envs(cfg: dict, n_arenas: int, seed: int):
    """`batched_env(n_arenas, **cfg)` reset with `seed`, and one single env per arena reset
    with that arena's seed, their first observations checked equal bitwise."""
    benv = curve_env.batched_env(n_arenas, **cfg)
    bobs, _ = benv.reset(seed=seed)
    envs = []
    for b in range(n_arenas):
        env = CurveTrackingEnv(**cfg)
        obs, _ = env.reset(seed=int(benv.arena_seeds[b]))
        assert all(o.tobytes() == bobs[b, int(a[6:])].tobytes() for a, o in obs.items())
        envs.append(env)
    return benv, envs


def run_episodes(cfg: dict, n_arenas: int, seed: int, steps: int):
    """Drive `batched_env(n_arenas, **cfg)` and one single env per arena (seeded with the
    arena's seed) with uniformly random actions for `steps` steps, comparing every step; a
    single env whose episode ends (no agent left) is reset without a seed, as `CurveVecEnv`
    resets its copies, and its next episode is compared too. Returns the batched env, the
    arenas' `ended` masks (steps, B) and their ended episodes' lengths (per arena)."""
    benv, envs = paired_envs(cfg, n_arenas, seed)
    rng = np.random.default_rng(seed)
    ended, lengths = [], [[] for _ in range(n_arenas)]
    cycles = np.zeros(n_arenas, dtype=np.int64)
    for _ in range(steps):
        actions = rng.uniform(-1, 1, (n_arenas, benv.n_slots, 9))
        bout = benv.step(actions)
        bobs, binfos = bout[0], bout[4]
        cycles += 1
        for b, env in enumerate(envs):
            out = env.step({a: actions[b, int(a[6:])] for a in env.agents})
            over = not env.agents
            assert bool(binfos["ended"][b]) == over
            assert_arena_equals(out, bout, b, over, env.info_keys)
            counters = env.message_counters.flat()
            if not over:
                assert dict(zip(benv.counter_names, benv.arena_counters[b].tolist())) == counters
                continue
            assert binfos["episode_length"][b] == cycles[b]
            assert dict(zip(benv.counter_names, binfos["final_counters"][b].tolist())) == counters
            lengths[b].append(int(cycles[b]))
            cycles[b] = 0
            obs, _ = env.reset()  # the next episode continues the env's generator
            slots = sorted(int(a[6:]) for a in obs)
            assert slots == np.flatnonzero(binfos["alive"][b]).tolist()
            assert all(o.tobytes() == bobs[b, int(a[6:])].tobytes() for a, o in obs.items())
            assert not np.delete(bobs[b], slots, axis=0).any()
        if "episode_length" in binfos:
            assert not binfos["episode_length"][~binfos["ended"]].any()
            assert not binfos["final_counters"][~binfos["ended"]].any()
        assert benv.cycles.tolist() == cycles.tolist()
        ended.append(binfos["ended"].copy())
    assert benv.episodes.tolist() == [len(x) + 1 for x in lengths]
    return benv, np.array(ended), lengths


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_each_arena_is_the_single_env_bitwise(name):
    """Every arena, step by step, gives the single env's observations, rewards, terminations,
    truncations and infos bitwise, under the reference policy with messages made random for a
    fifth of the robots (message loss and delay draw from each arena's own generator)."""
    _, singles, _ = run_both(CONFIGS[name], 3, seed=11, noise=True)
    # the protocol ran: the comparison covered its messages in every arena, and admissions in
    # some (in a 10 s arena whose grants the noise replaced there may be none)
    counters = [env.message_counters for env, _, _ in singles]
    assert all(c.by_type["ring"] > 0 for c in counters)
    assert sum(c.outcomes["admitted"] for c in counters) > 0


def test_robots_get_admitted_and_ring_uids_are_local():
    """The reference policy admits robots onto both curves in every arena (so requests, replies
    and ring messages crossed the bus), and what each arena observes names its own slots."""
    benv, singles, _ = run_both(CONFIGS["two_curves_schedule"], 2, seed=5, noise=False)
    for env, _, _ in singles:
        outcomes = env.message_counters.outcomes
        assert outcomes["admitted"] + outcomes["claimed"] > 0
    total = sum(env.message_counters.outcomes["admitted"] for env, _, _ in singles)
    assert benv.message_counters.outcomes["admitted"] == total
    delivered = sum(e.message_counters.delivered for e, _, _ in singles)
    assert benv.message_counters.delivered == delivered


def test_arenas_reset_themselves_at_max_cycles():
    """After max_cycles every arena truncates and starts over at once, its generator going
    on: the new episode is the single env's `reset()` without a seed after the first, its
    schedule included; `arena_seeds` stay the generators' seeds."""
    cfg = {"curves": TWO_CURVES, "n_robots": 5, "max_robots": 7, "max_cycles": 8,
           "schedule": [{"t": 0.2, "add": 2}, {"t": 0.3, "remove": 1}]}
    benv, ended, lengths = run_episodes(cfg, 2, seed=3, steps=cfg["max_cycles"] + 6)
    assert ended.tolist() == [[t == cfg["max_cycles"] - 1] * 2 for t in range(len(ended))]
    assert lengths == [[8], [8]] and benv.episodes.tolist() == [2, 2]
    assert benv.arena_seeds.tolist() == np.random.default_rng(3).integers(
        0, 2**63 - 1, size=2).tolist()
    assert benv.alive.sum(axis=1).tolist() == [6, 6]  # the second episodes' joins and leave


@pytest.mark.parametrize("physics", ["disc", "pymunk"])
def test_arenas_restart_by_themselves_as_the_single_env(physics):
    """Arenas end their episodes at different steps, when their robots have all left
    (terminations) or at the time limit, and each starts its next at once without touching
    the others: over four and more episodes per arena (message loss and delay drawing from
    its generator), every arena is bitwise its single env reset without a seed at each end."""
    cfg = {**STAGGERED, "physics": physics}
    _, ended, lengths = run_episodes(cfg, 4, seed=2, steps=80)
    assert all(len(x) >= 4 for x in lengths), lengths
    every = sorted({n for x in lengths for n in x})
    assert every == [10, 20], lengths  # emptied at 0.5 s and run to the time limit
    assert (ended.any(axis=1) & ~ended.all(axis=1)).any()  # not in lockstep


def test_same_seed_same_episodes():
    """Two batched envs of the same seed give identical arrays for two whole episodes."""
    cfg = {"curves": TWO_CURVES, "n_robots": 5, "max_robots": 7, "max_cycles": 12,
               "schedule": [{"t": 0.2, "add": 2}, {"t": 0.4, "remove": 2}], "message_loss": 0.5}
    runs = []
    for _ in range(2):
        benv = curve_env.batched_env(3, **cfg)
        rng = np.random.default_rng(0)
        trace = [benv.reset(seed=9)[0]]
        for _ in range(2 * cfg["max_cycles"]):
            obs, rew, term, trunc, infos = benv.step(rng.uniform(-1, 1, (3, benv.n_slots, 9)))
            trace += [obs, rew, term, trunc] + [infos[k] for k in sorted(infos)]
        runs.append(trace)
    assert len(runs[0]) == len(runs[1])
    for x, y in zip(*runs):
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes()


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2", None])
def test_bad_n_arenas_raises_naming_it(bad):
    with pytest.raises(ValueError, match="n_arenas"):
        curve_env.batched_env(bad)


def test_bad_actions_raise_naming_them():
    benv = curve_env.batched_env(2, curves=["circle"], n_robots=3, max_cycles=5)
    with pytest.raises(ValueError, match="reset"):
        benv.step(np.zeros((2, 3, 9)))
    benv.reset(seed=0)
    for bad in (np.zeros((2, 3, 8)), np.zeros((3, 3, 9)), [["a"]], None):
        with pytest.raises(ValueError, match="actions"):
            benv.step(bad)
    nan = np.zeros((2, 3, 9))
    nan[1, 2, 4] = np.nan
    with pytest.raises(ValueError, match=r"actions\[1, 2\]"):
        benv.step(nan)
    with pytest.raises(ValueError, match="arena_seeds"):
        benv.reset(options={"arena_seeds": [1]})
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match=r"arena_seeds'\]\[1\]"):
            benv.reset(options={"arena_seeds": [1, bad]})


def test_options_arena_seeds_give_those_episodes():
    """Seeds in `options` start those episodes; an arena given None (or every arena, on a
    reset without seed or options) keeps its generator, as the single env's `reset()`."""
    cfg = {"curves": ["circle"], "n_robots": 4, "max_cycles": 5}
    benv = BatchedCurveEnv(2, **cfg)
    obs, _ = benv.reset(options={"arena_seeds": [7, 8]})
    assert benv.arena_seeds.tolist() == [7, 8]
    env = CurveTrackingEnv(**cfg)
    env_obs, _ = env.reset(seed=8)
    assert all(o.tobytes() == obs[1, int(a[6:])].tobytes() for a, o in env_obs.items())
    for options in ({"arena_seeds": [9, None]}, None):
        obs, _ = benv.reset(options=options)
        env_obs, _ = env.reset()
        assert all(o.tobytes() == obs[1, int(a[6:])].tobytes() for a, o in env_obs.items())
    assert benv.arena_seeds.tolist() == [9, 8] and benv.episodes.tolist() == [1, 1]


@pytest.mark.parametrize("capacity", [8, 1])
def test_reference_policy_drives_the_batched_env_as_each_single_env(capacity, monkeypatch):
    """ReferencePolicy on the batched env ((B, S, D) -> (B, S, 9)) gives each arena the actions
    it gives that arena's single env, step by step, through the joins and leaves and into the
    next episode (its protocol memory restarts with the arena); robots get admitted in every
    arena, and to both curves. With list capacity 1 the stacked memory grows mid-call (and
    the call resumes where it stopped), as the single env's does."""
    monkeypatch.setattr(policy_module, "ArenaStates", partial(ArenaStates, capacity=capacity))
    cfg = CONFIGS["two_curves_schedule"]
    benv = curve_env.batched_env(2, **cfg)
    policy = ReferencePolicy(benv)
    obs, _ = benv.reset(seed=21)
    singles = single_envs(cfg, benv.arena_seeds)
    admitted = np.zeros((2, 2), dtype=np.int64)
    for t in range(cfg["max_cycles"] + 40):
        if t == cfg["max_cycles"]:  # the arenas started over: so do the single envs
            assert benv.episodes.tolist() == [2, 2]
            for b, (env, single_policy, _) in enumerate(singles):
                single_policy.reset()
                singles[b] = (env, single_policy, env.reset()[0])
        actions = policy(obs)
        assert actions.shape == (2, benv.n_slots, 9) and actions.dtype == np.float32
        assert not actions[~benv.alive].any()
        for b, (env, single_policy, env_obs) in enumerate(singles):
            act = single_policy(env_obs)
            assert sorted(act) == [f"robot_{i}" for i in np.flatnonzero(benv.alive[b])]
            for a, row in act.items():
                assert row.tobytes() == actions[b, int(a[6:])].tobytes(), (t, b, a)
            singles[b] = (env, single_policy, env.step(act)[0])
        obs, *_ = benv.step(actions)
        if t == cfg["max_cycles"] - 2:
            assigned = benv.assigned()
            admitted = np.stack([(assigned == c).sum(axis=1) for c in range(2)], axis=1)
            for b, (env, _, _) in enumerate(singles):
                counts = np.bincount([c for c in env.assigned.values() if c >= 0], minlength=2)
                assert counts.tolist() == admitted[b].tolist()
    assert (admitted.sum(axis=1) > 0).all() and (admitted.sum(axis=0) > 0).all(), admitted
    assert policy._arenas.capacity > capacity or capacity == 8  # the small memory grew


@pytest.mark.parametrize("cfg", [
    {"curves": TWO_CURVES, "n_robots": 4, "max_robots": 7, "max_cycles": 30,
     "obs_mode": "normalized", "infos": "light",
     "schedule": [{"t": 0.5, "add": 3}, {"t": 1.0, "remove": ["robot_1"]}]},
    {"curves": ["circle"], "n_robots": 0, "max_robots": 3, "max_cycles": 20, "infos": "none",
     "schedule": [{"t": 0.3, "add": 3}]},
    {"curves": ["circle", "ellipse"], "n_robots": 5, "max_cycles": 25, "actuation": "holonomic",
     "obs_mode": "normalized"},
], ids=["normalized_light", "empty_start", "holonomic_normalized"])
def test_uniform_random_actions_in_other_modes_match_the_single_env(cfg):
    """Uniformly random actions (random messages to random uids in every field) in the other
    observation and info modes, and arenas that start empty: every arena is the single env."""
    n_arenas = 3
    benv, envs = paired_envs(cfg, n_arenas, 1)
    rng = np.random.default_rng(1)
    for t in range(cfg["max_cycles"]):
        actions = rng.uniform(-1, 1, (n_arenas, benv.n_slots, 9))
        bout = benv.step(actions)
        for b, env in enumerate(envs):
            out = env.step({a: actions[b, int(a[6:])] for a in env.agents})
            assert_arena_equals(out, bout, b, t == cfg["max_cycles"] - 1, env.info_keys)
    assert set(bout[4]) >= {*envs[0].info_keys, "alive", "ended", "final_obs"}
