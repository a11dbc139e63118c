"""Time `World.step` and `World.state` per control step for 10, 100 and 1000 robots.

Run: `python -m benchmarks.physics_bench [--steps 200] [--substeps 16] [--physics disc]`
(`--physics`: the backend, pymunk's `physics.World` or `disc_world.DiscWorld`). Robots start on a grid
and drive random in-limit (v, omega) commands. 1000 e-puck discs (3.85 m^2) do not fit in the
2.0 m x 1.5 m arena, so the arena grows with n to keep about 13% of it covered.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from curve_env.disc_world import DiscWorld
from curve_env.physics import World
from curve_env.robot import RobotParams, wheel_limit

BACKENDS = {"pymunk": World, "disc": DiscWorld}


def bench(n: int, steps: int, substeps: int, actuation: str, seed: int = 0,
          physics: str = "pymunk") -> dict[str, float]:
    """Mean seconds per control step for `step` and for `state`."""
    params = RobotParams()
    scale = max(1.0, math.sqrt(n / 100.0))
    arena = (2.0 * scale, 1.5 * scale)
    cols = math.ceil(math.sqrt(n * arena[0] / arena[1]))
    rows = math.ceil(n / cols)
    xs, ys = np.meshgrid(np.linspace(0.1, arena[0] - 0.1, cols),
                         np.linspace(0.1, arena[1] - 0.1, rows))
    rng = np.random.default_rng(seed)
    world = BACKENDS[physics](params, n_slots=n, arena=arena, substeps=substeps,
                              actuation=actuation)
    world.add(np.arange(n), np.stack([xs.ravel(), ys.ravel()], 1)[:n],
              rng.uniform(-np.pi, np.pi, n))
    t_step = t_state = 0.0
    for k in range(steps):
        if actuation == "unicycle":
            raw = rng.uniform(-1.0, 1.0, (n, 2)) * [params.max_speed, params.max_omega]
            cmd = np.stack(wheel_limit(raw[:, 0], raw[:, 1], params), 1)
        else:
            cmd = rng.uniform(-1.0, 1.0, (n, 2)) * params.max_accel / math.sqrt(2.0)
        t0 = time.perf_counter()
        world.step(cmd)
        t1 = time.perf_counter()
        world.state()
        t2 = time.perf_counter()
        if k >= steps // 10:  # skip warm-up
            t_step += t1 - t0
            t_state += t2 - t1
    world.close()
    counted = steps - steps // 10
    return {"step": t_step / counted, "state": t_state / counted}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200, help="control steps per size")
    parser.add_argument("--substeps", type=int, default=16, help="physics substeps per step")
    parser.add_argument("--actuation", default="unicycle", choices=["unicycle", "holonomic"])
    parser.add_argument("--physics", default="pymunk", choices=list(BACKENDS))
    args = parser.parse_args()
    print(f"{args.physics}, {args.actuation}, {args.substeps} substeps per 50 ms control step")
    print(f"{'n':>6} {'step [ms]':>10} {'per substep [us]':>17} {'state [ms]':>11} "
          f"{'x real time':>12}")
    for n in (10, 100, 1000):
        steps = args.steps if n < 1000 else max(20, args.steps // 5)
        t = bench(n, steps, args.substeps, args.actuation, physics=args.physics)
        print(f"{n:>6} {t['step'] * 1e3:>10.3f} {t['step'] / args.substeps * 1e6:>17.1f} "
              f"{t['state'] * 1e3:>11.3f} {0.05 / (t['step'] + t['state']):>12.1f}")


if __name__ == "__main__":
    main()
