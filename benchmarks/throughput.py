"""Throughput benchmark of the env step, with issue 13's single-env targets.

    python -m benchmarks.throughput            # full run (about 7 minutes)
    python -m benchmarks.throughput --quick    # fewer steps and repeats (about 3 minutes)
    python -m benchmarks.throughput --backends # sections 8 and 9 only (about 2 minutes)

Prints figures only: medians over repeats in one process, no rendering, a 400-point circle,
unicycle actuation with the default 16 physics substeps, random in-bounds actions without
messages. Sections:

1. env steps/s and robot-steps/s at n = 1, 10, 100, 1000, without and with the reference
   controller computing the actions (`baselines.ReferencePolicy`), and the controller's share;
2. pymunk's own step at each n (16 x `cpSpaceStep` on the env's world, no Python): the
   floor of any step through pymunk, and so the ceiling of its steps/s;
3. the per-phase split of a step (perf_counter timers around each phase's function);
4. cost exponents: in n (100 -> 1000) and in curve resolution M (400 -> 40,000 points);
5. mpe2's `simple_spread` (v4 in mpe2 >= 1.2, v3 before) at n = 3, 10, 30, run alternately with
   curve_env at the same n: the median of the per-repeat ratios;
6. peak RSS of a fresh process that steps n = 1000;
7. batched training's VecEnv (`training.batched_vec_env.BatchedCurveVecEnv` on the batched env,
   disc physics, the reference's admission messages, 2 joins and 2 leaves per arena; 1,024
   arenas x 10 robots);
8. the physics backends (`physics="pymunk"` and `"disc"`) at n = 10, 100 and 1000 beside mpe2's
   simple_spread at N = 10, runs alternating in one process (the ratios are medians of the
   per-repeat ratios), pymunk's own step beside each, and the split of a step of each backend
   into physics and the rest;
9. issue 13's single-env targets against section 8's figures (n = 10 >= 12x mpe2 and, with
   `physics="disc"`, >= 40x; n = 100 >= 1,000 and n = 1,000 >= 90 steps/s, for each backend),
   and the earlier issue's properties (cost exponent, resolution, the reference's share).

The arena grows with n beyond 100 so the robot density stays that of n = 100 in 2.0 x 1.5 m.
Benchmarks print; tests never assert timings.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import subprocess
import sys
import time
from itertools import repeat

import numpy as np

import curve_env
from curve_env import rewards
from curve_env.env import INFO_KEYS

SIZES = (1, 10, 100, 1000)
PHASES = ("actions", "physics", "state", "projection", "comms", "after_bus", "dicts")
"""timed phases of a step (physics: the world's `drive`, which for disc physics reads the live
state in the same compiled call, so its state is 0 there; projection: onto the curve before the
bus, which on a step without messages (the benchmark's) the fused call does instead, so it is 0
then; comms: the bus, `MessageBus.idle` alone on such a step; after_bus: the pipeline's one
compiled call for the projection where the bus is idle, preview points, rings, neighbours,
observation and reward rows, with the Python around it, `Pipeline._fused`); the rest (target
choice, the pipeline's memory, records) is glue"""


def _arena_for(n: int) -> tuple[float, float]:
    """The 2.0 x 1.5 m arena, enlarged for large n so the robot density stays that of n = 100."""
    scale = max(1.0, math.sqrt(n / 100.0))
    return (2.0 * scale, 1.5 * scale)


def make_env(n: int, resolution: int = 400, physics: str = "pymunk"):
    return curve_env.parallel_env(curves="circle", n_robots=n, max_cycles=10**9,
                                  arena=_arena_for(n), curve_resolution=resolution,
                                  physics=physics)


def _actions(env, rng) -> dict:
    acts = {}
    for a in env.agents:
        x = rng.uniform(-1, 1, 9).astype(np.float32)
        x[3] = -1.0  # message type: none
        acts[a] = x
    return acts


def _steps_for(n: int, base: int) -> int:
    return max(20, base // max(1, n // 10))


class Runner:
    """One env at size n, stepped in timed runs; optionally the reference computes actions."""

    def __init__(self, n: int, resolution: int = 400, policy: str = "random",
                 physics: str = "pymunk") -> None:
        self.env = make_env(n, resolution, physics)
        self.obs, _ = self.env.reset(seed=0)
        self.acts = _actions(self.env, np.random.default_rng(0))
        self.ref = None
        if policy == "reference":
            from baselines import ReferencePolicy

            self.ref = ReferencePolicy(self.env)
            self.ref.reset()
        self.run(3)  # compile and warm caches outside the timed runs

    def run(self, steps: int) -> float:
        """steps/s of `steps` env steps (the reference's call included when it is on)."""
        env, ref, acts, obs = self.env, self.ref, self.acts, self.obs
        t0 = time.perf_counter()
        for _ in range(steps):
            if ref is not None:
                acts = ref(obs)
            obs, *_ = env.step(acts)
        rate = steps / (time.perf_counter() - t0)
        self.obs = obs
        return rate

    def close(self) -> None:
        self.env.close()


def paired_rates(n: int, steps: int, repeats: int) -> tuple[float, float]:
    """Median steps/s without and with the reference, runs alternating (noise hits both)."""
    plain, ref = Runner(n), Runner(n, policy="reference")
    a, b = [], []
    for _ in range(repeats):
        a.append(plain.run(steps))
        b.append(ref.run(steps))
    plain.close()
    ref.close()
    return statistics.median(a), statistics.median(b)


def pymunk_floor(n: int, samples: int) -> float:
    """Median time [s] of pymunk's own physics for one control step at size n: `substeps`
    calls of the C `cpSpaceStep`, no Python in between, timed after each of `samples` env
    steps with the benchmark's actions (so the world is in the states the env step sees)."""
    from curve_env.physics import _lib

    runner = Runner(n)
    env = runner.env
    world = env._world
    space, dt, sub = world._space._space, world.dt, world.substeps
    times = []
    for _ in range(samples):
        env.step(runner.acts)
        t0 = time.perf_counter()
        for _ in range(sub):
            _lib.cpSpaceStep(space, dt)
        times.append(time.perf_counter() - t0)
    runner.close()
    return statistics.median(times)


def dict_floor(n: int, repeats: int, full_infos: bool) -> float:
    """Median time [s] to build one step's five PettingZoo dicts for n agents from ready
    arrays (no env): obs row views, float rewards, termination and truncation flags, and infos
    either empty or with the env's per-agent content (`INFO_KEYS`: reward terms, eight scalars
    and `left`)."""
    names = [f"robot_{i}" for i in range(n)]
    obs = np.zeros((n, 100), dtype=np.float32)
    rew = np.zeros(n)
    terms = np.zeros((len(rewards.TERMS), n))
    scalars = np.zeros((8, n))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(20):
            obs_d = dict(zip(names, obs))
            rew_d = dict(zip(names, rew.tolist()))
            term_d, trunc_d = dict.fromkeys(names, False), dict.fromkeys(names, False)
            if full_infos:  # as env._agent_dicts with infos="full": flat keys, one row each
                cols = [*terms.tolist(), *(c.tolist() for c in scalars), repeat(False)]
                info_d = {a: dict(zip(INFO_KEYS, row)) for a, row in zip(names, zip(*cols))}
            else:
                info_d = {a: {} for a in names}
        times.append((time.perf_counter() - t0) / 20)
        del obs_d, rew_d, term_d, trunc_d, info_d
    return statistics.median(times)


def phase_split(n: int, steps: int, physics: str = "pymunk") -> tuple[float, dict[str, float]]:
    """Mean step time [s] and its split per phase [s], from `perf_counter` timers wrapped
    around each phase's function for this run (no profiler: the split adds up to the step;
    the timers themselves add about 1 us per phase)."""
    env = make_env(n, physics=physics)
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
    if physics == "disc":  # motion to live state in one call
        env._world.drive = timed("physics", env._world.drive)
    else:  # drive = step_live, then live
        env._world.step_live = timed("physics", env._world.step_live)
        env._world.live = timed("state", env._world.live)
    env._pipe._project_one = timed("projection", env._pipe._project_one)
    env._pipe._project_all = timed("projection", env._pipe._project_all)
    env._bus.step = timed("comms", env._bus.step)
    env._bus.idle = timed("comms", env._bus.idle)
    env._agent_dicts = timed("dicts", env._agent_dicts)
    env._pipe._fused = timed("after_bus", env._pipe._fused)
    try:
        for _ in range(5):
            env.step(acts)
        spent.update(dict.fromkeys(PHASES, 0.0))
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(acts)
        total = time.perf_counter() - t0
    finally:
        env.close()
    split = {k: v / steps for k, v in spent.items()}
    split["glue"] = max(0.0, total / steps - sum(split.values()))
    return total / steps, split


MPE2_SPREAD = "mpe/simple_spread-v4"
"""PettingZoo registry id of mpe2's simple_spread (mpe2 1.2 renamed simple_spread_v3 to _v4)"""


def make_simple_spread(n: int):
    """mpe2's simple_spread at n agents, continuous actions: through PettingZoo's registry where
    mpe2 registers it (mpe2 >= 1.2 on PettingZoo >= 1.27), else the module of mpe2 < 1.2."""
    import mpe2  # noqa: F401  (importing mpe2 registers its envs with PettingZoo)
    import pettingzoo

    if MPE2_SPREAD in getattr(pettingzoo, "parallel_registry", {}):
        return pettingzoo.make("parallel", MPE2_SPREAD, max_cycles=10**9, N=n,
                               continuous_actions=True)
    from mpe2 import simple_spread_v3  # mpe2 < 1.2: the module API

    return simple_spread_v3.parallel_env(N=n, max_cycles=10**9, continuous_actions=True)


class Mpe2:
    """mpe2's simple_spread at n agents with random continuous actions."""

    def __init__(self, n: int) -> None:
        self.env = make_simple_spread(n)
        self.env.reset(seed=0)
        self.acts = {a: self.env.action_space(a).sample() for a in self.env.agents}
        self.run(3)

    def run(self, steps: int) -> float:
        t0 = time.perf_counter()
        for _ in range(steps):
            self.env.step(self.acts)
        return steps / (time.perf_counter() - t0)


def mpe2_ratio(n: int, steps: int, repeats: int) -> tuple[float, float, float] | None:
    """(mpe2 steps/s, curve_env steps/s, median of per-repeat ratios), runs alternating;
    None if mpe2 is missing."""
    try:
        mpe = Mpe2(n)
    except ImportError:
        return None
    ours = Runner(n)
    m_rates, o_rates, ratios = [], [], []
    for _ in range(repeats):
        m = mpe.run(max(10, steps // 4))
        o = ours.run(steps)
        m_rates.append(m)
        o_rates.append(o)
        ratios.append(o / m)
    ours.close()
    mpe.env.close()
    return statistics.median(m_rates), statistics.median(o_rates), statistics.median(ratios)


BACKEND_SIZES = (10, 100, 1000)


def backend_rates(steps: int, repeats: int) -> dict[str, float]:
    """Print section 8: median env steps/s of physics="pymunk" and "disc" at n = 10, 100 and
    1000 and of mpe2's simple_spread at N = 10, one repeat of each in turn (noise hits all
    alike), the medians of the per-repeat ratios, pymunk's own step at each n, and the split of
    a step of each backend (physics vs the rest). Returns {"<physics>_<n>": steps/s,
    "<physics>_mpe2_10": ratio at n = 10 (if mpe2 is installed), "floor_<n>": pymunk's steps/s
    cap}."""
    try:
        mpe = Mpe2(10)
    except ImportError:
        mpe = None
        print("  mpe2 not installed (pip install 'curve_env[bench]'): no mpe2 column")
    out: dict[str, float] = {}
    for n in BACKEND_SIZES:
        runners = {p: Runner(n, physics=p) for p in ("pymunk", "disc")}
        k = _steps_for(n, steps)
        rates: dict[str, list[float]] = {"mpe2": [], "pymunk": [], "disc": []}
        for _ in range(repeats):
            if mpe is not None:
                rates["mpe2"].append(mpe.run(max(10, steps // 2)))
            for p, r in runners.items():
                rates[p].append(r.run(k))
        for r in runners.values():
            r.close()
        med = {p: statistics.median(v) for p, v in rates.items() if v}
        out.update({f"{p}_{n}": med[p] for p in ("pymunk", "disc")})
        out[f"floor_{n}"] = 1.0 / pymunk_floor(n, max(50, k))
        line = (f"  n={n:4d}: pymunk {med['pymunk']:8,.0f} steps/s (pymunk's own step caps it at "
                f"{out[f'floor_{n}']:,.0f}), disc {med['disc']:8,.0f} steps/s "
                f"({n * med['disc']:,.0f} robot-steps/s), disc / pymunk "
                f"{statistics.median(d / p for d, p in zip(rates['disc'], rates['pymunk'])):.2f}")
        if mpe is not None:
            ratios = {p: statistics.median(x / m for x, m in zip(rates[p], rates["mpe2"]))
                      for p in ("pymunk", "disc")}
            if n == 10:
                out.update({f"{p}_mpe2_10": v for p, v in ratios.items()})
            line += (f"; mpe2 N=10 alongside {med['mpe2']:8,.0f} steps/s, pymunk / mpe2 "
                     f"{ratios['pymunk']:.2f}, disc / mpe2 {ratios['disc']:.2f}")
        print(line)
    for n in (10, 100):
        for physics in ("pymunk", "disc"):
            step, split = phase_split(n, _steps_for(n, steps), physics=physics)
            phys = split["physics"]
            print(f"  {physics:>6} split n={n:4d}: step {step * 1e6:.0f} us, physics "
                  f"{phys * 1e6:.0f} us ({100 * phys / step:.0f}%), the rest "
                  f"{(step - phys) * 1e6:.0f} us: "
                  + ", ".join(f"{k} {v * 1e6:.0f}" for k, v in split.items() if k != "physics"))
    if mpe is not None:
        mpe.env.close()
    return out


def target_rows(b: dict[str, float]) -> list[tuple[str, float, bool]]:
    """Issue 13's single-env targets against `backend_rates`' figures."""
    rows = []
    for p, ratio in (("pymunk", 12.0), ("disc", 40.0)):
        if f"{p}_mpe2_10" in b:
            rows.append((f"n = 10 {p} >= {ratio:.0f}x mpe2 N = 10", b[f"{p}_mpe2_10"],
                         b[f"{p}_mpe2_10"] >= ratio))
    for n, goal in ((100, 1000.0), (1000, 90.0)):
        for p in ("pymunk", "disc"):
            rows.append((f"n = {n} {p} steps/s >= {goal:,.0f}", b[f"{p}_{n}"], b[f"{p}_{n}"] >= goal))
    return rows


_RSS_CODE = """
import sys
import numpy as np
sys.path.insert(0, {root!r})
from benchmarks.throughput import make_env, _actions
env = make_env({n})
env.reset(seed=0)
acts = _actions(env, np.random.default_rng(0))
for _ in range(50):
    env.step(acts)
status = dict(line.split(":", 1) for line in open("/proc/self/status"))
print(int(status["VmHWM"].split()[0]))
"""


def peak_rss_mib(n: int = 1000) -> float:
    """Peak RSS [MiB] (VmHWM: since exec, unlike ru_maxrss, which counts the forked parent) of
    a fresh Python process that makes the env with n robots and steps it 50 times (Linux)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, "-c", _RSS_CODE.format(root=root, n=n)], check=True,
                         capture_output=True, text=True).stdout.split()
    return int(out[-1]) / 1024.0


def batched_rate(quick: bool) -> float | None:
    """Median robot-steps/s of `BatchedCurveVecEnv.step` at 1,024 arenas x 10 robots
    (`benchmarks.batched`); None without the training extra (stable-baselines3)."""
    try:
        from benchmarks import batched
    except ImportError:
        return None
    return batched.vec_env_rate(1024, quick)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer steps and repeats")
    ap.add_argument("--backends", action="store_true", help="section 9 (physics backends) only")
    args = ap.parse_args(argv)
    reps = 3 if args.quick else 7
    base = 200 if args.quick else 800
    if args.backends:
        print(f"8. physics backends, env steps/s (median of {reps}), random actions, 400-point "
              "circle, unicycle, 16 substeps")
        _print_targets(target_rows(backend_rates(base, reps)))
        return
    results: dict[str, float] = {}

    print(f"1. env steps/s (median of {reps}), random actions, 400-point circle, unicycle, "
          "16 substeps")
    print(f"{'n':>6} {'steps/s':>9} {'robot-steps/s':>14} {'+reference':>11} {'ref share':>10}")
    rates = {}
    for n in SIZES:
        steps = _steps_for(n, base)
        rates[n], ref = paired_rates(n, steps, reps)
        share = 1.0 / ref - 1.0 / rates[n]  # the reference's time per step [s]
        results[f"ref_{n}"] = share * rates[n]
        print(f"{n:6d} {rates[n]:9.0f} {rates[n] * n:14.0f} {ref:11.0f} "
              f"{100 * share * rates[n]:9.0f}%")

    print("\n2. pymunk's own physics per control step (16 x cpSpaceStep, C only)")
    floors = {}
    for n in SIZES:
        floors[n] = pymunk_floor(n, max(50, _steps_for(n, base)))
        print(f"  n={n:4d}: {floors[n] * 1e6:8.0f} us -> at most {1 / floors[n]:8.0f} steps/s "
              f"through pymunk; the env step is {rates[n] * floors[n] * 100:3.0f}% pymunk")

    print("   the five PettingZoo dicts alone, from ready arrays (infos empty / as the env's)")
    for n in SIZES:
        lean, full = dict_floor(n, reps, False), dict_floor(n, reps, True)
        print(f"  n={n:4d}: {lean * 1e6:8.1f} us / {full * 1e6:8.1f} us")

    print("\n3. per-phase split of a step [us] (explicit timers)")
    for n in (10, 100, 1000):
        step, split = phase_split(n, _steps_for(n, base))
        print(f"  n={n:4d}: step {step * 1e6:.0f} us = "
              + ", ".join(f"{k} {v * 1e6:.0f}" for k, v in split.items()))

    exp_n = math.log(rates[100] / rates[1000]) / math.log(10.0)
    print(f"\n4. cost exponent in n (100 -> 1000): {exp_n:.2f}")
    res = {m: Runner(10, resolution=m) for m in (400, 40000)}
    growth = []
    for _ in range(reps):  # alternating runs
        r400 = res[400].run(base)
        growth.append(r400 / res[40000].run(base))
    for r in res.values():
        r.close()
    results["resolution"] = statistics.median(growth)
    print(f"   curve resolution 400 -> 40,000 points at n = 10: step cost x{results['resolution']:.2f}"
          f" (exponent in M {math.log(results['resolution']) / math.log(100.0):.3f})")

    print("\n5. mpe2 simple_spread vs curve_env, alternating runs, median of ratios")
    for n in (3, 10, 30):
        r = mpe2_ratio(n, base, reps)
        if r is None:
            print("  mpe2 not installed (pip install 'curve_env[bench]')")
            break
        print(f"  n={n:3d}: mpe2 {r[0]:8.0f} steps/s, curve_env {r[1]:8.0f} steps/s, "
              f"ratio {r[2]:.2f}")

    rss, rss1 = peak_rss_mib(1000), peak_rss_mib(1)
    print(f"\n6. peak RSS of a fresh process stepping n = 1000: {rss:.0f} MiB "
          f"(n = 1: {rss1:.0f} MiB, imports and compiled kernels)")

    vec = batched_rate(args.quick)
    if vec is None:
        print("\n7. batched VecEnv: needs the training extra (stable-baselines3)")
    else:
        print(f"\n7. batched VecEnv, 1,024 arenas x 10 robots, disc, admission and joins/leaves: "
              f"{vec:,.0f} robot-steps/s (python -m benchmarks.batched for more sizes)")

    print("\n8. physics backends (physics='pymunk' / 'disc') beside mpe2 simple_spread N = 10")
    rows = target_rows(backend_rates(base, reps)) + [
        ("cost exponent in n <= 1.1", exp_n, exp_n <= 1.1),
        ("resolution 400 -> 40k growth < 1.2x", results["resolution"], results["resolution"] < 1.2),
        ("reference adds <= 30% at n = 100", 100 * results["ref_100"], results["ref_100"] <= 0.3),
    ]
    _print_targets(rows)


def _print_targets(rows: list[tuple[str, float, bool]]) -> None:
    print("\n9. issue 13's single-env targets (one core)")
    for name, value, ok in rows:
        print(f"  {name:38s} {value:12,.2f}  {'met' if ok else 'NOT met'}")


if __name__ == "__main__":
    main()
