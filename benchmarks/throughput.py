"""Throughput benchmark: env steps/s at n = 1, 10, 100, 1000 robots, phase split, mpe2 ratio.

    python -m benchmarks.throughput            # full run (a few minutes)
    python -m benchmarks.throughput --quick    # fewer steps and repeats

Prints figures only (medians over repeats, one process, no rendering, 400-point curve,
unicycle actuation, random in-bounds actions with no messages). Benchmarks print; tests never
assert timings.
"""

from __future__ import annotations

import argparse
import math
import resource
import statistics
import time

import numpy as np

import curve_env
from curve_env import neighbours, observations, rewards

PHASES = ("actions", "physics", "state", "projection", "comms", "neighbours", "ring",
          "observations", "rewards")
"""timed phases of a step; the rest (decoding, glue, dict building) is reported as one"""


def _arena_for(n: int) -> tuple[float, float]:
    """The 2.0 x 1.5 m arena, enlarged for large n so the robot density stays that of n = 100."""
    scale = max(1.0, math.sqrt(n / 100.0))
    return (2.0 * scale, 1.5 * scale)


def make_env(n: int, resolution: int = 400):
    return curve_env.parallel_env(curves="circle", n_robots=n, max_cycles=10**9,
                                  arena=_arena_for(n), curve_resolution=resolution)


def _actions(env, rng) -> dict:
    acts = {}
    for a in env.agents:
        x = rng.uniform(-1, 1, 9).astype(np.float32)
        x[3] = -1.0  # message type: none
        acts[a] = x
    return acts


def steps_per_second(n: int, steps: int, repeats: int, resolution: int = 400,
                     policy: str = "random") -> float:
    """Median env steps/s over `repeats` runs of `steps` steps."""
    env = make_env(n, resolution)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    ref = None
    if policy == "reference":
        from baselines import ReferencePolicy

        ref = ReferencePolicy(env)
        ref.reset()
    rates = []
    for _ in range(repeats):
        acts = _actions(env, rng)
        t0 = time.perf_counter()
        for _ in range(steps):
            if ref is not None:
                acts = ref(obs)
            obs, *_ = env.step(acts)
        rates.append(steps / (time.perf_counter() - t0))
    env.close()
    return statistics.median(rates)


def phase_split(n: int, steps: int) -> tuple[float, dict[str, float]]:
    """Mean step time [s] and its split per phase [s], from `perf_counter` timers wrapped
    around each phase's function for this run (no profiler: the split adds up to the step)."""
    env = make_env(n)
    env.reset(seed=0)
    acts = _actions(env, np.random.default_rng(0))
    spent = dict.fromkeys(PHASES, 0.0)

    def timed(name, fn):
        def run(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[name] += time.perf_counter() - t0
        return run

    env._action_array = timed("actions", env._action_array)
    env._world.step = timed("physics", env._world.step)
    env._world.state = timed("state", env._world.state)
    env._project_all = timed("projection", env._project_all)
    env._bus.step = timed("comms", env._bus.step)
    modules = {"neighbours": (neighbours, "nearest"), "ring": (neighbours, "ring"),
               "observations": (observations, "build"), "rewards": (rewards, "compute")}
    saved = {name: getattr(mod, fn) for name, (mod, fn) in modules.items()}
    for name, (mod, fn) in modules.items():
        setattr(mod, fn, timed(name, saved[name]))
    try:
        for _ in range(5):
            env.step(acts)
        spent.update(dict.fromkeys(PHASES, 0.0))
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(acts)
        total = time.perf_counter() - t0
    finally:
        for name, (mod, fn) in modules.items():
            setattr(mod, fn, saved[name])
        env.close()
    split = {k: v / steps for k, v in spent.items()}
    split["decode, glue, dicts"] = max(0.0, total / steps - sum(split.values()))
    return total / steps, split


def mpe2_steps_per_second(n: int, steps: int, repeats: int) -> float | None:
    """simple_spread_v3 from mpe2 at n agents, random actions; None if mpe2 is missing."""
    try:
        from mpe2 import simple_spread_v3
    except ImportError:
        return None
    env = simple_spread_v3.parallel_env(N=n, max_cycles=10**9, continuous_actions=True)
    env.reset(seed=0)
    acts = {a: env.action_space(a).sample() for a in env.agents}
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(acts)
        rates.append(steps / (time.perf_counter() - t0))
    env.close()
    return statistics.median(rates)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer steps and repeats")
    args = ap.parse_args()
    reps = 3 if args.quick else 5
    base = 100 if args.quick else 400

    print("env steps/s (median of %d), random actions, 400-point circle, unicycle" % reps)
    print(f"{'n':>6} {'steps/s':>10} {'robot-steps/s':>14} {'+reference':>11}")
    rates = {}
    for n in (1, 10, 100, 1000):
        steps = max(20, base // max(1, n // 10))
        rates[n] = steps_per_second(n, steps, reps)
        try:
            ref = steps_per_second(n, steps, reps, policy="reference") if n <= 100 else None
        except ImportError:
            ref = None
        ref_s = f"{ref:11.0f}" if ref else f"{'-':>11}"
        print(f"{n:6d} {rates[n]:10.0f} {rates[n] * n:14.0f} {ref_s}")
    exp_n = math.log(rates[100] / rates[1000]) / math.log(10.0)
    print(f"cost exponent in n (100 -> 1000): {exp_n:.2f}")

    print("\nper-phase split of a step [us] (explicit timers)")
    for n in (10, 100, 1000):
        step, split = phase_split(n, max(20, base // max(1, n // 10)))
        print(f"  n={n:4d}: step {step * 1e6:.0f} us = "
              + ", ".join(f"{k} {v * 1e6:.0f}" for k, v in split.items()))

    r400 = steps_per_second(10, base, reps, resolution=400)
    r40k = steps_per_second(10, base, reps, resolution=40000)
    print(f"\ncurve resolution 400 -> 40,000 points at n = 10: step cost x{r400 / r40k:.2f}")

    print("\nmpe2 simple_spread_v3 (same process, random actions)")
    for n in (3, 10, 30):
        m = mpe2_steps_per_second(n, base, reps)
        if m is None:
            print("  mpe2 not installed (pip install 'curve_env[bench]')")
            break
        ours = rates[10] if n == 10 else steps_per_second(n, base, reps)
        print(f"  n={n:3d}: mpe2 {m:8.0f} steps/s, curve_env {ours:8.0f} steps/s, ratio {ours / m:.2f}")

    env = make_env(1000)
    env.reset(seed=0)
    acts = _actions(env, np.random.default_rng(0))
    for _ in range(20):
        env.step(acts)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(f"\npeak RSS of this process after n = 1000 steps: {rss:.0f} MiB")
    print("batched multi-arena VecEnv: not implemented yet")


if __name__ == "__main__":
    main()
