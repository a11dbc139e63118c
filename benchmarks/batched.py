"""Batched-form throughput: robot-steps/s of `BatchedSim.step` and `BatchedCurveVecEnv.step`.

    python -m benchmarks.batched            # B = 1, 64, 1024 arenas x 10 robots
    python -m benchmarks.batched --quick    # fewer steps and repeats

One thread (numba kernels are serial; torch is not involved), the default circle and config,
uniform random motion actions drawn before timing. `BatchedSim.step` is physics, projection,
neighbours, observations and rewards; the VecEnv step adds the motion-mode observation
transform, dones and infos. Figures are medians over repeats; the first step of each size
(compilation, caches) is not timed. Benchmarks print; tests never assert timings.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np

from curve_env.batched import BatchedSim
from training.batched_vec_env import BatchedCurveVecEnv

ROBOTS = 10
ARENAS = (1, 64, 1024)
CONFIG = {"curves": ["circle"], "n_robots": ROBOTS}


def _rates(step, actions: list[np.ndarray], rows: int, steps: int, repeats: int) -> float:
    """Median robot-steps/s of `steps` calls of `step(actions[k])` over `repeats` runs."""
    step(actions[0])
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k in range(steps):
            step(actions[k % len(actions)])
        rates.append(rows * steps / (time.perf_counter() - t0))
    return statistics.median(rates)


def _budget(arenas: int, quick: bool) -> tuple[int, int]:
    """(steps, repeats) for about the same robot-steps per size."""
    steps = max(20, int((2e5 if quick else 1e6) / (arenas * ROBOTS)))
    return min(steps, 2000), (3 if quick else 5)


def vec_env_rate(arenas: int, quick: bool, seed: int = 0) -> float:
    """Median robot-steps/s of `BatchedCurveVecEnv.step` at `arenas` x ROBOTS robots."""
    steps, repeats = _budget(arenas, quick)
    rows = arenas * ROBOTS
    rng = np.random.default_rng(seed)
    actions = [rng.uniform(-1, 1, (rows, 2)).astype(np.float32) for _ in range(8)]
    vec = BatchedCurveVecEnv(CONFIG, n_arenas=arenas, seed=seed)
    vec.reset()
    rate = _rates(vec.step, actions, rows, steps, repeats)
    vec.close()
    return rate


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps and repeats")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    print(f"robot-steps/s, {ROBOTS} robots per arena, circle, one thread (medians)")
    print(f"{'arenas':>7} {'BatchedSim.step':>16} {'VecEnv.step':>12}")
    for b in ARENAS:
        steps, repeats = _budget(b, args.quick)
        rows = b * ROBOTS
        actions = [rng.uniform(-1, 1, (rows, 2)).astype(np.float32) for _ in range(8)]
        sim = BatchedSim(b, CONFIG, seed=0)
        sim.reset()
        sim_rate = _rates(sim.step, actions, rows, steps, repeats)
        vec = BatchedCurveVecEnv(CONFIG, n_arenas=b, seed=0)
        vec.reset()
        vec_rate = _rates(vec.step, actions, rows, steps, repeats)
        print(f"{b:>7} {sim_rate:>16,.0f} {vec_rate:>12,.0f}")


if __name__ == "__main__":
    main()
