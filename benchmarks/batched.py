"""Batched training throughput: robot-steps/s of `BatchedCurveEnv.step` and `BatchedCurveVecEnv.step`.

    python -m benchmarks.batched                    # B = 1, 64, 1024 arenas x 10 robots, disc
    python -m benchmarks.batched --quick            # fewer steps and repeats
    python -m benchmarks.batched --physics pymunk

One thread (numba, BLAS and OpenMP; torch is not involved), the default circle, 10 robots at
reset and a schedule that adds 2 at 2 s and removes 2 at 4 s in every arena (12 slots), 400-step
episodes, so every timed stretch holds joins, leaves and admissions. Three columns:

- `env.step`: `curve_env.batched_env` driven by seeded uniform random motion actions without
  messages (drawn before timing): the whole task's physics, measure, observe and reward;
- `env + reference`: the same env driven by `baselines.ReferencePolicy` (its motion and its
  admission messages, so the message bus works too), the policy's time included;
- `VecEnv.step`: `training.batched_vec_env.BatchedCurveVecEnv`, what `training.train --batched`
  steps: random policy motion (drawn before timing), the reference policy's admission messages
  (`baselines.ReferencePolicy` on the batched env), the observation transform, dones and the
  per-index infos.

Robot-steps count the robots alive at each step. Figures are medians over repeats; the first
steps of each size (compilation, caches) are not timed. Benchmarks print; tests never assert
timings.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np

import curve_env
from baselines import ReferencePolicy
from curve_env.spaces import MsgType
from training.batched_vec_env import BatchedCurveVecEnv

ROBOTS = 10
ARENAS = (1, 64, 1024)
SCHEDULE = [{"t": 2.0, "add": 2}, {"t": 4.0, "remove": 2}]
"""every arena: 2 robots join at 2 s, 2 random robots leave at 4 s"""
CONFIG = {"curves": ["circle"], "n_robots": ROBOTS, "max_robots": ROBOTS + 2,
          "schedule": SCHEDULE, "max_cycles": 400}
WARMUP = 5
"""untimed steps before the first repeat"""


def _rate(step, alive, actions: list[np.ndarray], steps: int, repeats: int) -> float:
    """Median robot-steps/s of `steps` calls of `step(actions[k])` over `repeats` runs;
    `alive()` counts the robots of a step."""
    for k in range(WARMUP):
        step(actions[k % len(actions)])
    rates = []
    for _ in range(repeats):
        robot_steps = 0
        t0 = time.perf_counter()
        for k in range(steps):
            robot_steps += alive()
            step(actions[k % len(actions)])
        rates.append(robot_steps / (time.perf_counter() - t0))
    return statistics.median(rates)


def _budget(arenas: int, quick: bool) -> tuple[int, int]:
    """(steps, repeats) for about the same robot-steps per size."""
    steps = max(10, int((1e5 if quick else 4e5) / (arenas * ROBOTS)))
    return min(steps, 400), (3 if quick else 5)


def env_rate(arenas: int, quick: bool, physics: str = "disc", seed: int = 0,
             budget: tuple[int, int] | None = None) -> float:
    """Median robot-steps/s of `BatchedCurveEnv.step` (random motion, no messages) at `arenas`
    x ROBOTS robots; `budget` = (steps, repeats) replaces the default one."""
    steps, repeats = budget or _budget(arenas, quick)
    env = curve_env.batched_env(arenas, **CONFIG, physics=physics)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    n = arenas * env.n_slots
    none = np.full(n, -1)
    pool = []
    for _ in range(8):
        flat = env.codec.encode_many(rng.uniform(-1, 1, (n, 2)), none,
                                     np.full(n, int(MsgType.NONE)), none, none, none,
                                     np.zeros(n, bool), np.zeros(n, bool))
        pool.append(flat.reshape(arenas, env.n_slots, -1))
    rate = _rate(env.step, lambda: int(env.alive.sum()), pool, steps, repeats)
    env.close()
    return rate


def reference_rate(arenas: int, quick: bool, physics: str = "disc", seed: int = 0,
                   budget: tuple[int, int] | None = None) -> float:
    """Median robot-steps/s of `BatchedCurveEnv.step` driven by `ReferencePolicy` (its time
    included); `budget` as `env_rate`'s."""
    steps, repeats = budget or _budget(arenas, quick)
    env = curve_env.batched_env(arenas, **CONFIG, physics=physics)
    policy = ReferencePolicy(env)
    state = {"obs": env.reset(seed=seed)[0]}

    def step(_unused) -> None:
        state["obs"] = env.step(policy(state["obs"]))[0]

    rate = _rate(step, lambda: int(env.alive.sum()), [None], steps, repeats)
    env.close()
    return rate


def vec_env_rate(arenas: int, quick: bool, physics: str = "disc", seed: int = 0,
                 budget: tuple[int, int] | None = None) -> float:
    """Median robot-steps/s of `BatchedCurveVecEnv.step` (random policy motion, the
    reference's messages) at `arenas` x ROBOTS robots; `budget` as `env_rate`'s."""
    steps, repeats = budget or _budget(arenas, quick)
    vec = BatchedCurveVecEnv({**CONFIG, "physics": physics}, n_arenas=arenas, seed=seed)
    vec.reset()
    rng = np.random.default_rng(seed)
    pool = [rng.uniform(-1, 1, (vec.num_envs, 2)).astype(np.float32) for _ in range(8)]
    rate = _rate(vec.step, lambda: int(vec.active.sum()), pool, steps, repeats)
    vec.close()
    return rate


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps and repeats")
    parser.add_argument("--physics", choices=("pymunk", "disc"), default="disc",
                        help="the arenas' physics backend (config key physics)")
    parser.add_argument("--arenas", type=int, nargs="+", default=list(ARENAS),
                        help="arena counts to time")
    args = parser.parse_args(argv)
    print(f"robot-steps/s, {ROBOTS} robots per arena (+2 join, -2 leave), circle, physics "
          f"{args.physics}, one thread (medians)")
    print(f"{'arenas':>7} {'env.step':>10} {'env + reference':>16} {'VecEnv.step':>12}")
    for b in args.arenas:
        e = env_rate(b, args.quick, args.physics)
        r = reference_rate(b, args.quick, args.physics)
        v = vec_env_rate(b, args.quick, args.physics)
        print(f"{b:>7} {e:>10,.0f} {r:>16,.0f} {v:>12,.0f}", flush=True)


if __name__ == "__main__":
    main()
