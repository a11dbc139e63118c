"""RLlib env-runner sampling throughput: robot-steps/s, PettingZoo-wrapped env vs the batched env.

    python -m benchmarks.rllib_sampling                       # circle config, 16 arenas
    python -m benchmarks.rllib_sampling --config circle_schedule --arenas 64
    python -m benchmarks.rllib_sampling --quick

Runs in the rllib venv (scripts/ci_rllib.sh). One process, one core: a local Ray with one CPU,
no remote env runners (`num_env_runners=0`), torch, numba and BLAS on one thread. For each kind
a PPO algorithm is built from `training.rllib_train.ppo_config` on the same resolved config
(`--config` YAML, env and adapter sections: motion observations and actions, reference
messages), and its local env runner's `sample(num_timesteps=..., explore=True)` is timed, the
kinds alternating repeat by repeat so that a change of the machine's load hits them alike:

- `pettingzoo`: `JoinerParallelPettingZooEnv` over `AdaptedParallelEnv` (one arena, agent
  dicts, RLlib's `MultiAgentEnvRunner`), the env's default physics (pymunk);
- `batched`: `BatchedRLlibVectorEnv` over B arenas (RLlib's `SingleAgentEnvRunner`, one sub-env
  per robot slot), "disc" physics (what `--batched` trains on);
- `batched-pymunk`: the same with the pymunk physics of the PettingZoo env, to tell the
  batching from the physics.

Robot-steps are the env's own counts of robots that acted (`robot_steps`: the batched env
leaves out empty slots and reset steps). Each figure includes the policy's inference and
RLlib's episode bookkeeping; no learning. Medians over repeats, after one untimed sample.
Benchmarks print; tests never assert timings.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")

KINDS = ("pettingzoo", "batched", "batched-pymunk")


def build(kind: str, config_name: str, arenas: int):
    """(algorithm, robot-step counter of its local env runner) for `kind`."""
    from training import rllib_train

    given = {"config": config_name, "num_env_runners": 0, "seed": 0}
    if kind != "pettingzoo":
        given["batched"] = arenas
    config = rllib_train.resolve(given)
    if kind == "batched-pymunk":
        config["env"]["physics"] = "pymunk"
    algo = rllib_train.ppo_config(config).build_algo()
    runner = algo.env_runner
    if kind == "pettingzoo":
        envs = [e.unwrapped for e in runner.env.envs]
        return algo, lambda: sum(e.robot_steps for e in envs)
    env = runner.env.unwrapped
    return algo, lambda: env.robot_steps


def main(argv: list[str] | None = None) -> dict[str, float]:
    """Print robot-steps/s of each kind; returns {kind: median robot-steps/s}."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default="circle", help="training config (name or path)")
    parser.add_argument("--arenas", type=int, default=16, help="arenas of the batched env")
    parser.add_argument("--steps", type=int, default=40,
                        help="control steps per timed sample of the batched env (every arena)")
    parser.add_argument("--pz-steps", type=int, default=200,
                        help="control steps per timed sample of the PettingZoo env")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--kinds", nargs="+", default=list(KINDS), choices=KINDS)
    parser.add_argument("--quick", action="store_true", help="steps 10, pz-steps 60, repeats 2")
    args = parser.parse_args(argv)
    if args.quick:
        args.steps, args.pz_steps, args.repeats = 10, 60, 2
    for name in ("arenas", "steps", "pz_steps", "repeats"):
        if getattr(args, name) < 1:
            raise ValueError(f"{name} must be >= 1, got {getattr(args, name)}")

    import ray
    import torch
    from ray.tune.registry import register_env

    from training.rllib_env import BATCHED_ENV_NAME, ENV_NAME, make_batched_env, make_env

    torch.set_num_threads(1)
    ray.init(num_cpus=1, include_dashboard=False)
    register_env(ENV_NAME, make_env)
    register_env(BATCHED_ENV_NAME, make_batched_env)
    built = {}
    try:
        for kind in args.kinds:
            algo, count = build(kind, args.config, args.arenas)
            runner = algo.env_runner
            # RLlib counts env steps: the PettingZoo arena's, or one per sub-env (robot slot)
            timesteps = args.pz_steps if kind == "pettingzoo" else args.steps * runner.num_envs
            runner.sample(num_timesteps=timesteps, explore=True)  # untimed: compile, warm up
            built[kind] = (algo, runner, count, timesteps)
        rates: dict[str, list[float]] = {k: [] for k in built}
        for _ in range(args.repeats):
            for kind, (_, runner, count, timesteps) in built.items():
                before = count()
                t0 = time.perf_counter()
                runner.sample(num_timesteps=timesteps, explore=True)
                rates[kind].append((count() - before) / (time.perf_counter() - t0))
    finally:
        for algo, *_ in built.values():
            algo.stop()
        ray.shutdown()
    print(f"config {args.config}; per sample: {args.pz_steps} control steps of the PettingZoo "
          f"env, {args.steps} of {args.arenas} batched arenas; median of {args.repeats}, 1 core")
    out = {}
    for kind, r in rates.items():
        out[kind] = statistics.median(r)
        print(f"{kind:16s} {out[kind]:10.0f} robot-steps/s   "
              f"(min {min(r):.0f}, max {max(r):.0f})")
    if "pettingzoo" in out:
        for kind, rate in out.items():
            if kind != "pettingzoo":
                print(f"{kind} / pettingzoo: {rate / out['pettingzoo']:.1f}x")
    return out


if __name__ == "__main__":
    main()
