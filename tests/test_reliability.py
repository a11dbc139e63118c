"""Reliability: bad configs and messages, pickling, resets, close; validation under python -O."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import curve_env

NAN = float("nan")
INF = float("inf")

# (config overrides, the word the ValueError must name)
BAD_CONFIGS = [
    ({"n_robots": -1}, "n_robots"),
    ({"n_robots": 1.5}, "n_robots"),
    ({"n_robots": True}, "n_robots"),
    ({"max_robots": -2}, "max_robots"),
    ({"max_cycles": 0}, "max_cycles"),
    ({"max_cycles": "100"}, "max_cycles"),
    ({"actuation": "tank"}, "actuation"),
    ({"render_mode": "ascii"}, "render_mode"),
    ({"arena": [0.0, 1.5]}, "arena"),
    ({"arena": [2.0]}, "arena"),
    ({"arena": [NAN, 1.5]}, "arena"),
    ({"control_dt": 0.0}, "control_dt"),
    ({"control_dt": NAN}, "control_dt"),
    ({"control_dt": 2.0}, "control_dt"),
    ({"substeps": 0}, "substeps"),
    ({"spacing": -0.1}, "spacing"),
    ({"spacing": NAN}, "spacing"),
    ({"desired_speed": 0.0}, "desired_speed"),
    ({"desired_speed": 1.0}, "desired_speed"),
    ({"comm_radius": 0.0}, "comm_radius"),
    ({"comm_radius": 0.05}, "comm_radius"),
    ({"sensing_radius": INF}, "sensing_radius"),
    ({"n_neighbours": 0}, "n_neighbours"),
    ({"n_inbox": 0}, "n_inbox"),
    ({"preview_distances": []}, "preview_distances"),
    ({"preview_distances": [0.1, -0.1]}, "preview_distances"),
    ({"robot": {"mass": -0.1}}, "mass"),
    ({"robot": {"radius": 0.0}}, "radius"),
    ({"robot": {"mass": NAN}}, "mass"),
    ({"robot": {"wheels": 2}}, "wheels"),
    ({"reward": {"distance": -1.0}}, "reward.distance"),
    ({"reward": {"bogus": 1.0}}, "bogus"),
    ({"bogus": 1}, "bogus"),
    ({"n_robots": 5, "max_robots": 3}, "max_robots"),
    ({"n_robots": 400}, "fit"),
    ({"schedule": [{"t": -1, "add": 1}]}, "schedule"),
    ({"schedule": [{"t": 1, "add": -1}]}, "schedule"),
    ({"schedule": [{"t": 1, "jump": 1}]}, "jump"),
    ({"schedule": [{"add": 1}]}, "schedule"),
    ({"schedule": [{"t": 5, "add": 1}, {"t": 1, "add": 1}]}, "schedule"),
    ({"schedule": "soon"}, "schedule"),
    ({"curves": []}, "curves"),
    ({"curves": "no_such_curve"}, "no_such_curve"),
    ({"curves": ["circle"] * 5}, "max_curves"),
    ({"curves": {"type": "circle", "center": [1.9, 0.75], "radius": 0.5}}, "arena"),
    ({"curves": {"type": "circle", "center": [1.0, 0.75], "radius": 0.02}}, "radius"),
    ({"curve_resolution": 5}, "curve_resolution"),
    ({"claim_tolerance": 0.0}, "claim_tolerance"),
    ({"n_robots": 10**400}, "n_robots"),
    ({"max_robots": 10**12}, "max_robots"),
    ({"substeps": 10**9}, "substeps"),
    ({"actuation": "holonomic", "substeps": 4}, "substeps"),
    ({"reward": {"collision": 1e308}}, "reward.collision"),
    ({"schedule": [{"t": 1, "remove": ["robot_0"]}, {"t": 2, "remove": ["robot_0"]}]},
     "schedule[1]"),
]


@pytest.mark.parametrize("overrides, word", BAD_CONFIGS, ids=[str(i) for i in range(len(BAD_CONFIGS))])
def test_bad_config_raises_value_error_naming_it(overrides, word):
    with pytest.raises(ValueError) as err:
        curve_env.parallel_env(**{"curves": "circle", **overrides})
    assert word.lower() in str(err.value).lower(), str(err.value)


def test_bad_configs_under_python_O_in_a_subprocess():
    """Validation never relies on assert: the same table raises under -O, and nothing aborts."""
    code = textwrap.dedent(
        f"""
        import json, sys
        sys.path.insert(0, {os.getcwd()!r})
        import curve_env
        cases = json.loads(sys.stdin.read())
        for over, word in cases:
            try:
                curve_env.parallel_env(**{{"curves": "circle", **over}})
                print("NO ERROR", word)
            except ValueError as e:
                print("OK" if word.lower() in str(e).lower() else "WRONG", word)
        """
    )
    cases = json.dumps(BAD_CONFIGS, allow_nan=True)
    out = subprocess.run([sys.executable, "-O", "-c", code], input=cases, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.strip().splitlines()
    assert len(lines) == len(BAD_CONFIGS)
    assert all(line.startswith("OK") for line in lines), [x for x in lines if not x.startswith("OK")]


def test_random_messages_never_overfill_a_curve():
    """Random (mostly malformed) communication actions: no crash, capacity never exceeded."""
    env = curve_env.parallel_env(
        curves=[{"type": "builtin", "name": "circle", "spacing": 0.6},
                {"type": "builtin", "name": "ellipse", "spacing": 0.9}],
        n_robots=14, max_cycles=400, comm_radius=1.0, sensing_radius=1.0,
    )
    obs, _ = env.reset(seed=2)
    rng = np.random.default_rng(2)
    while env.agents:
        acts = {a: rng.uniform(-1, 1, 9).astype(np.float32) for a in env.agents}
        _obs, *_ = env.step(acts)
        counts = np.bincount([c for c in env.assigned.values() if c >= 0], minlength=2)
        assert np.all(counts <= env.capacities), (counts, env.capacities)
    c = env.message_counters
    assert c.sent > 0 and c.malformed + c.out_of_range + c.delivered + c.inbox_overflow >= 1


def _rollout(env, seed: int, steps: int) -> list[np.ndarray]:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [np.stack([obs[a] for a in sorted(obs)])]
    for _ in range(steps):
        if not env.agents:
            break
        obs, *_ = env.step({a: rng.uniform(-1, 1, 9).astype(np.float32) for a in env.agents})
        out.append(np.stack([obs[a] for a in sorted(obs)]))
    return out


def test_pickle_round_trip_behaves_like_the_original():
    env = curve_env.parallel_env(curves="ellipse", n_robots=5, max_cycles=100)
    clone = pickle.loads(pickle.dumps(env))
    for x, y in zip(_rollout(env, 7, 60), _rollout(clone, 7, 60)):
        np.testing.assert_array_equal(x, y)


def test_reset_after_long_episode_equals_fresh_env():
    used = curve_env.parallel_env(curves="circle", n_robots=6, max_cycles=3000,
                                  schedule=[{"t": 10, "add": 2}, {"t": 20, "remove": 3}])
    _rollout(used, 1, 800)
    fresh = curve_env.parallel_env(curves="circle", n_robots=6, max_cycles=3000,
                                   schedule=[{"t": 10, "add": 2}, {"t": 20, "remove": 3}])
    for x, y in zip(_rollout(used, 5, 300), _rollout(fresh, 5, 300)):
        np.testing.assert_array_equal(x, y)


def test_close_twice_and_step_after_close():
    env = curve_env.parallel_env(curves="circle", n_robots=2, render_mode="rgb_array")
    env.reset(seed=0)
    env.render()
    env.close()
    env.close()
    with pytest.raises(ValueError, match="reset"):
        env.step({})


def test_worlds_do_not_leak_c_memory():
    """pymunk 7.4's batch Buffers never free their C arrays; World frees them. Without the
    frees RSS grows by about 4.9 MiB over these 3000 cycles (measured); the allocator's own
    noise reaches about 1.5 MiB with numba's cache warm, so the bound is 3 MiB."""
    import gc

    from curve_env.physics import World
    from curve_env.robot import RobotParams

    def rss_kib() -> int:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") // 1024

    def cycle(close: bool) -> None:
        w = World(RobotParams(), n_slots=6)
        w.add(np.arange(4), np.c_[np.linspace(0.3, 1.7, 4), np.full(4, 0.75)], np.zeros(4))
        w.step(np.zeros((6, 2)))
        w.add(np.arange(4, 6), np.c_[np.linspace(0.5, 1.5, 2), np.full(2, 0.3)], np.zeros(2))
        w.remove(np.arange(2))
        if close:
            w.close()

    for close in (True, False):
        for _ in range(100):
            cycle(close)
        gc.collect()
        before = rss_kib()
        for _ in range(3000):
            cycle(close)
        gc.collect()
        assert rss_kib() - before < 3072, f"RSS grew {rss_kib() - before} KiB over 3000 worlds"
