"""Soak run: long random-action episodes at the action bounds, memory, workers, determinism.

    python -m benchmarks.soak                       # the full soak (hours on 2 cores)
    python -m benchmarks.soak --steps 20000 --seeds 2 --resets 200 --frames 200 --workers 2 \
        --worker-steps 2000 --det-steps 2000        # a short run (minutes)

Prints figures only. Checks every control step: NaN state, robots outside the arena, the largest
robot-robot overlap and wall penetration; robots join and leave about every 50 steps.
"""

from __future__ import annotations

import argparse
import gc
import os
import pickle
import subprocess
import sys
import time

import numpy as np
from scipy.spatial import cKDTree

import curve_env


def _rss_mib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _bound_actions(env, rng) -> dict:
    """Random actions at the bounds of the motion box, with random messages."""
    acts = {}
    for a in env.agents:
        x = rng.uniform(-1, 1, 9)
        x[:2] = rng.choice([-1.0, 1.0], size=2)
        acts[a] = x.astype(np.float32)
    return acts


def physics_soak(steps: int, seed: int, n: int = 50) -> dict:
    """Random bound actions with joins/leaves every ~50 steps; worst violations seen."""
    env = curve_env.parallel_env(curves="circle", n_robots=n, max_robots=n + steps // 25 + 10,
                                 max_cycles=steps + 1)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    r = env.cfg.robot.radius
    w, h = env.cfg.arena
    worst = {"nan": 0, "outside": 0, "overlap_m": 0.0, "wall_m": 0.0}
    for t in range(steps):
        env.step(_bound_actions(env, rng))
        if t % 50 == 25 and len(env.agents) > n // 2:
            env.remove_robots([env.agents[int(rng.integers(len(env.agents)))]])
        if t % 50 == 0 and env._next_slot < env.cfg.max_robots:
            env.add_robots(1)
        st = env._world.state()
        p = st.position[st.alive]
        worst["nan"] += int(~np.isfinite(p).all())
        worst["outside"] += int(((p < 0) | (p > (w, h))).any(axis=1).sum())
        wall = np.max(np.r_[r - p[:, 0], r - p[:, 1], p[:, 0] - (w - r), p[:, 1] - (h - r), 0.0])
        worst["wall_m"] = max(worst["wall_m"], float(wall))
        if len(p) > 1:
            d, _ = cKDTree(p).query(p, k=2)
            worst["overlap_m"] = max(worst["overlap_m"], float(2 * r - d[:, 1].min()))
    env.close()
    return worst


def memory_soak(resets: int, steps: int, frames: int) -> dict:
    env = curve_env.parallel_env(curves="circle", n_robots=10, max_cycles=10**9,
                                 render_mode="rgb_array")
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    for _ in range(50):
        env.step(_bound_actions(env, rng))
    gc.collect()
    base = _rss_mib()
    for i in range(resets):
        env.reset(seed=i)
    for _ in range(steps):
        env.step(_bound_actions(env, rng))
    gc.collect()
    after_steps = _rss_mib()
    env.render()
    gc.collect()
    before_frames = _rss_mib()
    for _ in range(frames):
        env.render()
    gc.collect()
    out = {"resets_steps_growth_mib": after_steps - base,
           "frames_growth_mib": _rss_mib() - before_frames}
    env.close()
    env.close()
    return out


def worker_soak(workers: int, steps: int) -> dict:
    """SubprocVecEnv over the single-robot Gymnasium view; counts worker deaths."""
    import gymnasium
    from stable_baselines3.common.vec_env import SubprocVecEnv

    pickle.dumps(curve_env.parallel_env(curves="circle", n_robots=4))

    def make(i):
        return lambda: gymnasium.make(curve_env.SINGLE_ROBOT_ID, neighbours=2, max_cycles=300)

    vec = SubprocVecEnv([make(i) for i in range(workers)])
    vec.seed(0)
    vec.reset()
    deaths = 0
    rng = np.random.default_rng(0)
    for _ in range(steps // workers):
        try:
            vec.step(rng.uniform(-1, 1, (workers, 2)).astype(np.float32))
        except (EOFError, BrokenPipeError):
            deaths += 1
            break
    alive = sum(p.is_alive() for p in vec.processes)
    vec.close()
    return {"worker_deaths": deaths + (workers - alive)}


DET_CODE = """
import hashlib, sys, numpy as np, curve_env
steps = int(sys.argv[1])
env = curve_env.parallel_env(curves=["circle", "peanut"], n_robots=8, max_robots=8 + steps // 25,
                             max_cycles=steps, schedule=[{"t": 0.05 * k, "add": 1, "remove": 1}
                                                         for k in range(50, steps, 50)])
obs, _ = env.reset(seed=123)
rng = np.random.default_rng(123)
h = hashlib.sha256()
while env.agents:
    obs, rew, *_ = env.step({a: rng.uniform(-1, 1, 9).astype(np.float32) for a in env.agents})
    for a in sorted(obs):
        h.update(obs[a].tobytes()); h.update(np.float64(rew[a]).tobytes())
print(h.hexdigest())
"""


def determinism(steps: int) -> bool:
    digests = set()
    for hs in ("0", "4242"):
        out = subprocess.run([sys.executable, "-c", DET_CODE, str(steps)], capture_output=True,
                             text=True, check=True, env=dict(os.environ, PYTHONHASHSEED=hs))
        digests.add(out.stdout.strip())
    return len(digests) == 1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=100_000, help="steps per seed (issue: 10^5 x 10)")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--resets", type=int, default=10_000)
    ap.add_argument("--mem-steps", type=int, default=100_000)
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--workers", type=int, default=8)
    ap.add_argument("--worker-steps", type=int, default=100_000)
    ap.add_argument("--det-steps", type=int, default=10_000)
    args = ap.parse_args()
    t0 = time.time()
    total = {"nan": 0, "outside": 0, "overlap_m": 0.0, "wall_m": 0.0}
    for seed in range(args.seeds):
        w = physics_soak(args.steps, seed)
        total = {k: (max if k.endswith("_m") else int.__add__)(total[k], w[k]) for k in total}
        print(f"seed {seed}: {w}", flush=True)
    print(f"physics: {args.steps * args.seeds} steps, 50 robots, joins/leaves every ~50 steps: "
          f"NaN states {total['nan']}, robots outside {total['outside']}, "
          f"max overlap {total['overlap_m'] * 1e3:.2f} mm, max wall penetration "
          f"{total['wall_m'] * 1e3:.2f} mm")
    mem = memory_soak(args.resets, args.mem_steps, args.frames)
    print(f"memory: {args.resets} resets + {args.mem_steps} steps grew RSS by "
          f"{mem['resets_steps_growth_mib']:.1f} MiB; {args.frames} rgb frames by "
          f"{mem['frames_growth_mib']:.1f} MiB; close() twice ok")
    work = worker_soak(args.workers, args.worker_steps)
    print(f"SubprocVecEnv: {args.workers} workers, {args.worker_steps} steps: "
          f"{work['worker_deaths']} worker deaths")
    print(f"determinism over {args.det_steps} steps with joins/leaves, two processes, "
          f"different PYTHONHASHSEED: {'identical' if determinism(args.det_steps) else 'DIFFERENT'}")
    print(f"wall time {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
