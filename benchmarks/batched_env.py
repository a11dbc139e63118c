"""Throughput of the batched env carrying the whole task: robot-steps/s and where the time goes.

    python -m benchmarks.batched_env                  # 1,024 arenas x 10 robots
    python -m benchmarks.batched_env --arenas 64 --steps 100
    python -m benchmarks.batched_env --physics disc
    python -m benchmarks.batched_env --protocol paper    # the admission run's protocol
    python -m benchmarks.batched_env --physics disc --vmas --repeats 3   # beside VMAS

Two runs on one core (numba, BLAS and OpenMP threads 1; torch is not imported):

- admission: `ReferencePolicy` drives `curve_env.batched_env(B, ...)` with its admission
  messages on the default circle, and a schedule that adds 2 robots at 2 s and removes 2 at
  4 s in every arena (10 robots at reset, 12 slots); robot-steps count the robots alive;
- motion only: the same arenas without a schedule, driven by seeded random motion actions with
  no message (drawn before timing), so the figure is the env's alone.

Each run first drives a 2-arena copy of its env through a whole episode (every schedule event
and a restart), so that no kernel compiles (or loads from numba's cache) inside the timed steps
(a join at 2 s comes after the warm-up; after a source edit numba's cache is empty); then it
starts from `reset`, steps `--warmup` times untimed and then `--steps` times timed. The split comes from `perf_counter` timers around the env's phases:
physics (`WorldStack.step`: B pymunk worlds; `DiscStack.step`: one compiled call for every
arena), reading the worlds' state, the pipeline's
measure/observe/reward (`Pipeline.observe` less the bus), the message bus (`MessageBus.step`),
the policy, and the rest of `step` (actions, decoding, the schedule, output arrays). Benchmarks
print; tests never assert timings.

`--vmas` runs VMAS's `navigation` (`benchmarks.vmas_peer`: 1,024 envs x 10 agents, CPU, one
torch thread; the peer of issue 13's targets, >= 4x VMAS with admission) in the same process,
alternating with the two runs `--repeats` times (VMAS, admission, VMAS, motion only, ...), and
prints each run's ratio to the VMAS runs beside it (the median of the per-repeat ratios).
"""

from __future__ import annotations

import argparse
import os
import time

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np

import curve_env
from baselines import ReferencePolicy
from curve_env.config import PROTOCOLS, EnvConfig
from curve_env.spaces import MOTION, ActionCodec, MsgType

ROBOTS = 10
SCHEDULE = [{"t": 2.0, "add": 2}, {"t": 4.0, "remove": 2}]
"""every arena: 2 robots join at 2 s, 2 random robots leave at 4 s"""
ADMISSION = {"curves": ["circle"], "n_robots": ROBOTS, "max_robots": ROBOTS + 2,
             "schedule": SCHEDULE, "max_cycles": 400}
MOTION_ONLY = {"curves": ["circle"], "n_robots": ROBOTS, "max_cycles": 400}
PARTS = ("physics", "state", "pipeline", "bus", "policy")


class _Timers:
    """Seconds spent in each of `PARTS`, from wrappers around the env's objects."""

    def __init__(self) -> None:
        self.spent = dict.fromkeys(PARTS, 0.0)

    def wrap(self, name: str, fn):
        def run(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.spent[name] += time.perf_counter() - t0
        return run

    def install(self, env) -> None:
        """Time `env`'s physics, state reads, pipeline and bus (call after `reset`)."""
        physics = env._physics
        physics.step = self.wrap("physics", physics.step)
        physics.live = self.wrap("state", physics.live)
        env._pipe.observe = self.wrap("pipeline", env._pipe.observe)
        env._pipe.bus.step = self.wrap("bus", env._pipe.bus.step)

    def reset(self) -> None:
        self.spent = dict.fromkeys(PARTS, 0.0)


def run(config: dict, arenas: int, steps: int, warmup: int, policy: bool, seed: int = 0) -> dict:
    """Robot-steps/s and the split [s per step] of `steps` timed steps."""
    if warmup:
        _compile(config, policy, seed)
    env = curve_env.batched_env(arenas, **config)
    obs, _ = env.reset(seed=seed)
    timers = _Timers()
    timers.install(env)
    if policy:
        act = timers.wrap("policy", ReferencePolicy(env))
    else:
        act = _random_motion(env, seed)
    for _ in range(warmup):
        obs, *_ = env.step(act(obs))
    timers.reset()
    robot_steps = 0
    t0 = time.perf_counter()
    for _ in range(steps):
        robot_steps += int(env.alive.sum())
        obs, *_ = env.step(act(obs))
    total = time.perf_counter() - t0
    counters = env.message_counters
    env.close()
    split = {k: v / steps for k, v in timers.spent.items()}
    split["pipeline"] -= split["bus"]  # the bus runs inside the pipeline's observe
    split["rest of step"] = total / steps - sum(split.values())
    return {"rate": robot_steps / total, "env_rate": robot_steps / (total - timers.spent["policy"]),
            "step": total / steps, "split": split, "sent": counters.sent,
            "admitted": counters.outcomes["admitted"] + counters.outcomes["claimed"]}


def _random_motion(env, seed: int):
    """A policy for `env` cycling through 8 seeded random motion actions (B, S, 9) with no
    target and no message, drawn now."""
    rng = np.random.default_rng(seed)
    codec = ActionCodec(n_curves=env.cfg.max_curves, max_robots=env.n_slots)
    pool = []
    for _ in range(8):
        a = np.zeros((env.n_arenas, env.n_slots, 9), dtype=np.float32)
        a[..., MOTION] = rng.uniform(-1, 1, (env.n_arenas, env.n_slots, 2))
        flat = a.reshape(-1, 9)
        flat[:] = codec.encode_many(flat[:, MOTION], np.full(len(flat), -1),
                                    np.full(len(flat), int(MsgType.NONE)),
                                    *(np.full(len(flat), -1),) * 3,
                                    np.zeros(len(flat), bool), np.zeros(len(flat), bool))
        pool.append(a)
    count = iter(range(10**12))

    def act(_obs):
        return pool[next(count) % len(pool)]
    return act


def _compile(config: dict, policy: bool, seed: int) -> None:
    """One episode and one more step of a 2-arena env of `config` (the reference policy or
    random motion), untimed: every kernel the timed run reaches is compiled by then."""
    env = curve_env.batched_env(2, **config)
    obs, _ = env.reset(seed=seed)
    act = ReferencePolicy(env) if policy else _random_motion(env, seed)
    for _ in range(env.max_cycles + 1):
        obs, *_ = env.step(act(obs))
    env.close()


def _show(name: str, r: dict) -> None:
    print(f"{name}: {r['rate']:,.0f} robot-steps/s with the policy, {r['env_rate']:,.0f} env "
          f"alone; {r['step'] * 1e3:.1f} ms per step; messages sent {r['sent']:,}, "
          f"admissions {r['admitted']:,}")
    for part, sec in r["split"].items():
        print(f"    {part:<13} {sec * 1e3:8.2f} ms  {100 * sec / r['step']:5.1f} %")


def _beside_vmas(args, configs: dict[str, tuple[dict, bool]]) -> None:
    """Each of `configs` (name: (config, policy)) alternating with VMAS navigation, `--repeats`
    times; prints the median rates and ratios."""
    import statistics

    from benchmarks.vmas_peer import VmasNavigation

    peer = VmasNavigation(args.arenas, ROBOTS)
    peer.run(5)  # warm-up
    vmas_steps = max(10, args.steps // 2)
    for name, (config, policy) in configs.items():
        ours, theirs, ratios = [], [], []
        for _ in range(args.repeats):
            v = peer.agent_steps_per_s(vmas_steps)
            r = run(config, args.arenas, args.steps, args.warmup, policy=policy)
            ours.append(r["rate"])
            theirs.append(v)
            ratios.append(r["rate"] / v)
        print(f"{name}: {statistics.median(ours):,.0f} robot-steps/s (runs "
              + ", ".join(f"{x:,.0f}" for x in ours) + f"); VMAS navigation alongside "
              f"{statistics.median(theirs):,.0f} agent-steps/s (runs "
              + ", ".join(f"{x:,.0f}" for x in theirs)
              + f"); ratio {statistics.median(ratios):.2f} (runs "
              + ", ".join(f"{x:.2f}" for x in ratios) + ")")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arenas", type=int, default=1024)
    parser.add_argument("--steps", type=int, default=200, help="timed steps per run")
    parser.add_argument("--warmup", type=int, default=20, help="untimed steps first")
    parser.add_argument("--physics", choices=("pymunk", "disc"), default="pymunk",
                        help="the arenas' physics backend (config key physics)")
    parser.add_argument("--protocol", choices=PROTOCOLS, default=EnvConfig().protocol,
                        help="the admission protocol of the admission run (config key protocol; "
                             "default: the env's)")
    parser.add_argument("--vmas", action="store_true",
                        help="alternate each run with VMAS navigation in this process")
    parser.add_argument("--repeats", type=int, default=3, help="with --vmas: runs of each")
    args = parser.parse_args(argv)
    print(f"{args.arenas} arenas x {ROBOTS} robots, circle, one thread; {args.steps} timed steps "
          f"after {args.warmup}")
    print(f"physics: {args.physics}, protocol: {args.protocol}")
    runs = {"admission + joins/leaves, ReferencePolicy": (
                {**ADMISSION, "physics": args.physics, "protocol": args.protocol}, True),
            "motion only, random motion actions": ({**MOTION_ONLY, "physics": args.physics},
                                                   False)}
    if args.vmas:
        _beside_vmas(args, runs)
        return
    for name, (config, policy) in runs.items():
        _show(name, run(config, args.arenas, args.steps, args.warmup, policy=policy))

if __name__ == "__main__":
    main()
