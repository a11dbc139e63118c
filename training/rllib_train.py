"""Train one PPO policy shared by every robot on Ray RLlib: `python -m training.rllib_train`.

```bash
python -m training.rllib_train --config circle --iterations 50 --seed 0
python -m training.rllib_train --curves circle --robots 6 --schedule '[{"t": 20, "add": 2}]'
python -m training.rllib_train --address auto --num-env-runners 16 --iterations 500   # cluster
python -m training.rllib_train --config circle_schedule --batched 16 --hp n_steps=8   # batched env
```

The configuration is the SB3 script's (`training.train.resolve`: defaults < `--config` YAML <
flags), with the same env and adapter flags: `--curves`, `--robots`, `--max-robots`,
`--actuation`, `--schedule`, `--max-cycles`, `--reward NAME=VALUE`, `--obs-mode`, `--comms`,
`--learn-comms`, `--residual`. So the YAML `env` and `adapter` sections pose the same problem to
both engines (`training.rllib_env.AdaptedParallelEnv`); robots that join mid-episode get their
spaces from `possible_agents` (`training.rllib_env.JoinerParallelPettingZooEnv`). Every robot maps
to the one module `shared` (parameter sharing).

`--batched N` trains on N arenas of `curve_env.batched_env` per env runner instead
(`training.rllib_env.BatchedRLlibVectorEnv`: RLlib's single-agent runner over a gymnasium
`VectorEnv` of N x max_robots sub-envs, one per robot slot, one module `default_policy`; the
SB3 batched VecEnv's observations, actions, rewards and infos, and the NEXT_STEP autoreset
its docstring describes). Physics is "disc" unless the env section names one. An env step is
then one robot slot's step, so `n_steps` x N x max_robots env steps make a batch, as SB3's
`--batched` rollout; `robot_steps` and `rollout/ep_rew_mean` count robots only (the env's
counters, `BatchedRLlibVectorEnv.robot_steps` and `pop_robot_returns`).

Hyperparameters: the YAML `ppo` section and `--hp NAME=VALUE` use SB3 names, translated by
`SB3_TO_RLLIB` (`n_steps` x the config's `train.n_envs` = env steps per batch); a name not in
that table goes to `PPOConfig.training(...)` unchanged, and so does a YAML `rllib` section
(applied last). Keys RLlib has no counterpart for (`log_std_init`, ...) are reported and ignored.

Output, under `runs/<scenario>__rllib_ppo__<seed>__<unix time>/` (or `--run-dir`):

| file | what |
|---|---|
| `config.json` | the resolved configuration: env, adapter, RLlib training kwargs, seed |
| `progress.csv` | one row per iteration: env and robot steps, returns, episodes, seconds |
| `env_runners.json` | with `--num-env-runners`: each runner's Ray node id and address, pid, env steps |
| `checkpoints/iter_<k>/` | every `--checkpoint-every` iterations (`Algorithm.from_checkpoint`) |
| `checkpoint/` | the final checkpoint; `training.rllib_env.RLlibPolicy` evaluates it |

Running on a Ray cluster
------------------------
The same script trains on a cluster; only `--address` and `--num-env-runners` change. Every node
needs this project installed the same way (`pip install torch==2.13.0`, then
`pip install -e '.[rllib]'`, as `scripts/ci_rllib.sh` does).

1. On the head node: `ray start --head --port 6379` (it also serves Ray Client on port 10001).
2. On each worker node: `ray start --address <head-ip>:6379`.
3. On a node of the cluster: `python -m training.rllib_train --address auto --num-env-runners 16`,
   or from a machine outside it, through Ray Client:
   `python -m training.rllib_train --address ray://<head-ip>:10001 --num-env-runners 16`.

Each env runner is a Ray actor with one CPU; sampling scales with `--num-env-runners`, the
learner stays in the driver (`num_learners=0`). Without `--address` a local Ray is started.
Run files are written where the driver runs. `--runner-resource NAME=AMOUNT` makes each runner
need a custom resource, e.g. one slot per node (`ray start --resources '{"slot": 1}'`) to spread
them; `env_runners.json` says where they ran. `scripts/ray_two_nodes.py` does all this on two
nodes of one machine (`ray.cluster_utils.Cluster`).
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from training.cli import parse_given
from training.train import EnvArgs

SHARED = "shared"
"""id of the one RLModule every robot maps to"""
SB3_TO_RLLIB = {
    "learning_rate": "lr", "gamma": "gamma", "gae_lambda": "lambda_", "clip_range": "clip_param",
    "ent_coef": "entropy_coeff", "vf_coef": "vf_loss_coeff", "max_grad_norm": "grad_clip",
    "n_epochs": "num_epochs", "batch_size": "minibatch_size",
}
"""SB3 PPO keyword -> PPOConfig.training keyword (same meaning)"""
MODEL_CONFIG = "model_config"
"""key of the training kwargs that goes to the RLModuleSpec instead (network shape)"""
SB3_ONLY = ("log_std_init", "normalize_advantage", "target_kl", "use_sde", "sde_sample_freq",
            "clip_range_vf", "ortho_init", "activation_fn")
"""SB3 keywords (or policy_kwargs) without an RLlib counterpart here: ignored with a note"""


@dataclass
class Args(EnvArgs):
    config: str | None = None
    """YAML config, a packaged name (circle: training/configs/) or a path: env, adapter, ppo,
    rllib sections"""
    scenario: str | None = None
    """scenario name for the run name (default: the config's, else the first curve)"""
    seed: int = 0
    """seed of the env runners (env resets) and the policy"""
    run_dir: str | None = None
    """output directory (default runs/<scenario>__rllib_ppo__<seed>__<unix time>)"""
    iterations: int = 10
    """PPO iterations (each: sample one batch, update the policy)"""
    num_env_runners: int = 0
    """sampling actors; 0 samples in the driver process (local runs)"""
    checkpoint_every: int = 10
    """save checkpoints/iter_<k>/ every this many iterations (0: only the final checkpoint/)"""
    address: str | None = None
    """Ray cluster to join: 'auto' (started with `ray start` on this node), a GCS address
    'host:port', or 'ray://host:10001' (Ray Client)"""
    runner_resource: list[str] | None = None
    """custom Ray resource NAME=AMOUNT each env runner needs (repeatable), e.g. a per-node slot
    to spread the runners over the nodes that offer it"""
    batched: int = 0
    """arenas of the batched env per env runner (`BatchedRLlibVectorEnv`, one sub-env per robot
    slot); 0 trains on the PettingZoo env"""
    hp: list[str] | None = None
    """hyperparameter override NAME=VALUE (repeatable; SB3 names are translated, others passed on)"""


def resolve(given: dict[str, Any]) -> dict[str, Any]:
    """The run configuration: env and adapter as `training.train.resolve` makes them, PPO kwargs."""
    from curve_env.config import EnvConfig
    from training import train as sb3_train
    from training.configs import load_config

    shared = {f.name for f in fields(sb3_train.Args)}
    base = sb3_train.resolve({k: v for k, v in given.items() if k in shared})
    doc = load_config(given["config"]) if given.get("config") else {}
    # fail here, with the env's message, not in an actor
    env_cfg = EnvConfig.from_kwargs(**base["env"])
    arenas = int(base["train"].get("batched") or 0)
    per_batch = arenas * max(env_cfg.max_robots, 1) if arenas else int(base["train"]["n_envs"])
    training, ignored = rllib_training(base["hyperparameters"], per_batch)
    training.update((doc or {}).get("rllib") or {})
    args = Args(**given)
    for name, low in (("iterations", 1), ("num_env_runners", 0), ("checkpoint_every", 0)):
        if getattr(args, name) < low:
            raise ValueError(f"{name} must be >= {low}, got {getattr(args, name)}")
    run = {k: getattr(args, k) for k in ("iterations", "num_env_runners", "checkpoint_every",
                                          "address", "run_dir")}
    run["runner_resources"] = runner_resources(args.runner_resource or [])
    run["batched"] = arenas
    if arenas:
        from training.batched_vec_env import DEFAULT_PHYSICS

        run["physics"] = base["env"].get("physics", DEFAULT_PHYSICS)
    run["num_envs_per_env_runner"] = per_batch if arenas else 1
    return {"scenario": base["scenario"], "algo": "rllib_ppo", "seed": args.seed,
            "config_file": args.config, "env": base["env"], "adapter": base["adapter"],
            "training": training, "ignored_hyperparameters": ignored, "run": run}


def runner_resources(items: list[str]) -> dict[str, float]:
    """{name: amount} from `--runner-resource NAME=AMOUNT` items."""
    out: dict[str, float] = {}
    for item in items:
        name, _, amount = item.partition("=")
        try:
            value = float(amount)
        except ValueError:
            value = math.nan
        if not name.strip() or not math.isfinite(value) or value <= 0:
            raise ValueError(f"runner_resource must be NAME=AMOUNT with AMOUNT > 0, got {item!r}")
        out[name.strip()] = value
    return out


def rllib_training(hp: dict[str, Any], n_envs: int = 1) -> tuple[dict[str, Any], list[str]]:
    """(PPOConfig.training kwargs, ignored keys) from SB3-named or RLlib-named hyperparameters."""
    out: dict[str, Any] = {}
    ignored: list[str] = []
    for k, v in hp.items():
        if k == "n_steps":
            out["train_batch_size_per_learner"] = int(v) * max(1, n_envs)
        elif k == "policy_kwargs":
            for pk, pv in (v or {}).items():
                if pk == "net_arch" and isinstance(pv, list):
                    out[MODEL_CONFIG] = {"fcnet_hiddens": list(pv), "fcnet_activation": "tanh"}
                else:
                    ignored.append(f"policy_kwargs.{pk}")
        elif k in SB3_TO_RLLIB:
            out[SB3_TO_RLLIB[k]] = v
        elif k in SB3_ONLY:
            ignored.append(k)
        else:
            out[k] = v
    return out, ignored


def ppo_config(config: dict[str, Any]):
    """The PPOConfig: one shared module, `num_env_runners` samplers, seeded; with
    `run.batched` the batched env as one vector env per runner."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    from training.rllib_env import ADAPTER_KEY, ARENAS_KEY, BATCHED_ENV_NAME, ENV_NAME

    training = dict(config["training"])
    run = config["run"]
    module = RLModuleSpec(model_config=training.pop(MODEL_CONFIG, None))
    env_config = {**config["env"], ADAPTER_KEY: config["adapter"]}
    ppo = PPOConfig()
    if run.get("batched"):
        batched = {**env_config, ARENAS_KEY: run["batched"]}
        ppo = (ppo.environment(BATCHED_ENV_NAME, env_config=batched)
               .env_runners(num_envs_per_env_runner=run["num_envs_per_env_runner"],
                            gym_env_vectorize_mode="vector_entry_point")
               .rl_module(rl_module_spec=module))
    else:
        ppo = (ppo.environment(ENV_NAME, env_config=env_config)
               .multi_agent(policies={SHARED}, policy_mapping_fn=lambda agent_id, *a, **kw: SHARED)
               .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={SHARED: module})))
    # The adapter clips the policy's output into its Box(-1, 1) (`compose_actions`), so RLlib's
    # per-item unsquash onto that same box (a deep copy and a tree map per robot) is not needed.
    ppo = ppo.environment(normalize_actions=False, clip_actions=False)
    return (
        ppo.env_runners(num_env_runners=run["num_env_runners"], num_cpus_per_env_runner=1,
                        custom_resources_per_env_runner=run["runner_resources"])
        .learners(num_learners=0)
        .training(**training)
        .debugging(seed=config["seed"])
    )


def env_runner_placement(algo) -> list[dict[str, Any]]:
    """Where each remote env runner ran: Ray node id and address, process id, and the env steps
    its own envs took (`JoinerParallelPettingZooEnv.env_steps`; RLlib's lifetime counters are
    synchronised across runners, so they cannot tell)."""

    def where(runner) -> dict[str, Any]:
        import os

        import ray

        envs = getattr(runner.env, "envs", None) or [runner.env]  # a vector env of ours: itself
        return {"node_id": ray.get_runtime_context().get_node_id(),
                "node_ip": ray.util.get_node_ip_address(), "pid": os.getpid(),
                "env_steps": sum(getattr(e.unwrapped, "env_steps", 0) for e in envs)}

    return algo.env_runner_group.foreach_env_runner(where, local_env_runner=False)


def batched_counts(algo) -> tuple[int, list[float]]:
    """(robot steps sampled so far, robot episode returns since the last call) over every env
    runner's `BatchedRLlibVectorEnv` (the driver's own when there are no remote runners)."""

    def counts(runner) -> tuple[int, list[float]]:
        env = runner.env.unwrapped
        return env.robot_steps, env.pop_robot_returns()

    local = algo.config.num_env_runners == 0
    got = algo.env_runner_group.foreach_env_runner(counts, local_env_runner=local)
    return sum(n for n, _ in got), [r for _, rs in got for r in rs]


def progress_row(it: int, result: dict[str, Any], seconds: float,
                 batched: tuple[int, list[float]] | None = None) -> dict[str, Any]:
    """One progress.csv row; SB3's column names let evaluate's learning-curve plot read it.
    `batched`: `batched_counts` (the robots' steps and returns; RLlib's count empty slots)."""
    runners = result.get("env_runners", {})
    if batched is None:
        per_agent = runners.get("agent_episode_returns_mean") or {}
        robot_return = (sum(per_agent.values()) / len(per_agent)) if per_agent else None
        robot_steps = int(sum((runners.get("num_agent_steps_sampled_lifetime") or {}).values()))
    else:
        robot_steps, returns = batched
        robot_return = sum(returns) / len(returns) if returns else None
    return {
        "iteration": it,
        "time/total_timesteps": int(result.get("num_env_steps_sampled_lifetime", 0)),
        "robot_steps": int(robot_steps),
        "rollout/ep_rew_mean": robot_return,
        "episode_return_mean": runners.get("episode_return_mean"),
        "episodes": int(runners.get("num_episodes_lifetime", 0)),
        "seconds": round(seconds, 2),
    }


def main(argv: list[str] | None = None) -> Path:
    """Resolve the configuration, train, checkpoint; returns the run directory."""
    import ray
    import torch
    from ray.tune.registry import register_env

    from training.rllib_env import BATCHED_ENV_NAME, ENV_NAME, make_batched_env, make_env

    given = parse_given(Args, argv, __doc__.split("\n\n")[0])
    config = resolve(given)
    for key in config["ignored_hyperparameters"]:
        print(f"note: hyperparameter {key!r} has no RLlib counterpart here; ignored")
    torch.set_num_threads(1)  # more threads made PPO far slower on the 2-core machines here
    run = config["run"]
    seed = config["seed"]
    run_dir = Path(run["run_dir"] or
                   f"runs/{config['scenario']}__rllib_ppo__{seed}__{int(time.time())}").resolve()
    run_dir.mkdir(parents=True, exist_ok=True)
    config["argv"] = list(sys.argv[1:] if argv is None else argv)
    (run_dir / "config.json").write_text(json.dumps(config, indent=1, default=str))

    if run["address"] is None:
        ray.init(num_cpus=run["num_env_runners"] + 1, include_dashboard=False)
    else:
        ray.init(address=run["address"])
    register_env(ENV_NAME, make_env)
    register_env(BATCHED_ENV_NAME, make_batched_env)
    algo = None
    t0 = time.time()
    try:
        algo = ppo_config(config).build_algo()
        with (run_dir / "progress.csv").open("w", newline="") as f:
            writer = None
            for it in range(1, run["iterations"] + 1):
                result = algo.train()
                counts = batched_counts(algo) if run["batched"] else None
                row = progress_row(it, result, time.time() - t0, counts)
                if writer is None:
                    writer = csv.DictWriter(f, fieldnames=list(row))
                    writer.writeheader()
                writer.writerow(row)
                f.flush()
                ret = row["rollout/ep_rew_mean"]
                print(f"iter {it:4d}  env steps {row['time/total_timesteps']}  robot steps "
                      f"{row['robot_steps']}  robot return {'n/a' if ret is None else f'{ret:.4g}'}"
                      f"  {row['seconds']} s", flush=True)
                if run["checkpoint_every"] and it % run["checkpoint_every"] == 0:
                    algo.save_to_path(str(run_dir / "checkpoints" / f"iter_{it}"))
        if run["num_env_runners"]:
            placement = env_runner_placement(algo)
            (run_dir / "env_runners.json").write_text(json.dumps(placement, indent=1))
            for i, p in enumerate(placement):
                print(f"env runner {i}: node {p['node_id'][:12]} ({p['node_ip']}), pid {p['pid']}, "
                      f"{p['env_steps']} env steps")
        algo.save_to_path(str(run_dir / "checkpoint"))
    finally:
        if algo is not None:
            algo.stop()
        ray.shutdown()
    print(f"trained {run['iterations']} iterations in {time.time() - t0:.0f} s -> {run_dir}")
    return run_dir


if __name__ == "__main__":
    main()
