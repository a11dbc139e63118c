"""Train one policy shared by all robots with Stable-Baselines3: `python -m training.train`.

```bash
python -m training.train --config circle --algo ppo \
    --total-timesteps 2000000 --seed 0            # -> runs/circle__ppo__0__<time>/
python -m training.train --algo sac --total-timesteps 5000 --run-dir /tmp/sac --robots 4
```

Reads top to bottom: arguments (defaults < `--config` YAML, by name or path < flags), the env
adapter (`training.vec_env.CurveVecEnv`: one SB3 env index per robot slot, so the network is
shared by all robots), the algorithm, callbacks, `learn`, save. A run directory holds

| file | what |
|---|---|
| `config.json` | the resolved configuration (env, adapter, algorithm hyperparameters, seed) and `observation`: the selection and scales `ObsTransform` applies |
| `model.zip` | the final model, also rewritten at every time-based checkpoint (latest) |
| `checkpoints/model_<steps>.zip` | checkpoints every `--checkpoint-minutes` and every `--checkpoint-steps` |
| `progress.csv`, `events.out.tfevents.*` | SB3 logger: CSV and TensorBoard (`tensorboard --logdir runs`) |
| `eval.csv` | periodic evaluation: tracking metrics of the current policy on fixed seeds |

TensorBoard scalars beyond SB3's own: `reward_terms/<term>` (mean per robot-step of each
unweighted reward term), `tracking/abs_distance`, `tracking/admitted_fraction` (from training
steps), and `eval/<metric>` (`curve_env.metrics` keys, every `--eval-every` steps).

A `model.zip` is a pickle-bearing archive: loading one from an untrusted source can run
arbitrary code (see `training.policies`).
"""

from __future__ import annotations

import csv
import json
import sys
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import configure

from curve_env import rewards
from curve_env.env import REWARD_INFO_KEYS
from training.cli import parse_given
from training.configs import load_config
from training.vec_env import AdapterOptions, CurveVecEnv

ALGOS = {"ppo": PPO, "sac": SAC}


@dataclass
class EnvArgs:
    """Env and adapter flags shared by the SB3 and RLlib training scripts."""

    curves: list[str] | None = None
    """curves to train on (repeatable)"""
    robots: int | None = None
    """robots at reset (n_robots)"""
    max_robots: int | None = None
    """robot slots (default: n_robots plus the schedule's joins)"""
    actuation: str | None = None
    """'unicycle' or 'holonomic'"""
    schedule: str | None = None
    """joins/leaves as JSON, e.g. '[{"t": 10, "add": 2}, {"t": 20, "remove": 1}]'"""
    max_cycles: int | None = None
    """control steps per training episode"""
    reward: list[str] | None = None
    """reward weight override NAME=VALUE (repeatable; names in curve_env.config.RewardWeights)"""
    learn_comms: bool | None = None
    """the policy also drives the communication part (full Box(9) action)"""
    residual: bool | None = None
    """policy motion output is added to the reference controller's command"""
    residual_scale: float | None = None
    """scale of the residual motion output"""
    obs_mode: str | None = None
    """'motion' (scaled subset for motion) or 'full' (the env observation as is)"""
    comms: str | None = None
    """source of messages when not learned: 'reference' or 'none'"""


@dataclass
class Args(EnvArgs):
    config: str | None = None
    """YAML config: a packaged name (circle, circle_schedule, mixed_curves: training/configs/) or
    a file path; flags override it"""
    scenario: str | None = None
    """scenario name for the run name (default: the config's, else the first curve)"""
    algo: str = "ppo"
    """'ppo' or 'sac'"""
    total_timesteps: int = 100_000
    """robot-steps to train for (one per slot per control step)"""
    seed: int = 0
    """seed of the env copies (seed + copy at the first reset), torch and numpy"""
    run_dir: str | None = None
    """output directory (default runs/<scenario>__<algo>__<seed>__<unix time>)"""
    n_envs: int = 1
    """env copies; SB3 sees n_envs x max_robots envs"""
    batched: int = 0
    """train on this many arenas of the batched numba form (training.batched_vec_env), not the
    pymunk env (0: off); one curve, fixed robots, motion obs, no comms (evaluation stays in
    the pymunk env)"""
    hp: list[str] | None = None
    """algorithm hyperparameter override NAME=VALUE (repeatable, YAML-parsed value)"""
    max_minutes: float = 0.0
    """stop training after this many wall-clock minutes and save (0: no limit)"""
    checkpoint_minutes: float = 3.0
    """wall-clock minutes between checkpoints (also rewrites model.zip)"""
    checkpoint_steps: int = 0
    """timesteps between extra checkpoints (0: off)"""
    eval_every: int = 0
    """timesteps between evaluations of the current policy (0: off)"""
    eval_episodes: int = 1
    """episodes per periodic evaluation"""
    eval_seconds: float = 40.0
    """length of an evaluation episode [s]"""
    eval_settle: float = 20.0
    """settling time of the evaluation metrics [s]"""
    eval_seed: int = 10_000
    """first seed of the periodic evaluations (fixed across the run)"""
    torch_threads: int = 1
    """torch CPU threads (more made PPO about 30x slower on the 2-core machines here)"""
    progress_bar: bool = True
    """show a tqdm progress bar"""
    verbose: int = 0
    """SB3 verbosity (1 prints the logger table to stdout)"""


ENV_FLAGS = {"curves": "curves", "robots": "n_robots", "max_robots": "max_robots",
             "actuation": "actuation", "max_cycles": "max_cycles"}
ADAPTER_FLAGS = ("learn_comms", "residual", "residual_scale", "obs_mode", "comms")


def resolve(given: dict[str, Any]) -> dict[str, Any]:
    """The run configuration: Args defaults < YAML config < command-line flags."""
    import yaml

    args = Args(**given)
    doc: dict[str, Any] = {}
    if args.config:
        doc = load_config(args.config)
    train = {**{f.name: getattr(Args(), f.name) for f in fields(Args)}, **doc.get("train", {}), **given}
    if train["algo"] not in ALGOS:
        raise ValueError(f"algo must be one of {sorted(ALGOS)}, got {train['algo']!r}")
    env = dict(doc.get("env", {}))
    for flag, key in ENV_FLAGS.items():
        if given.get(flag) is not None:
            env[key] = given[flag]
    if given.get("schedule"):
        env["schedule"] = json.loads(given["schedule"])
    reward = dict(env.get("reward", {}))
    for item in given.get("reward") or []:
        k, _, v = item.partition("=")
        reward[k.strip()] = float(v)
    if reward:
        env["reward"] = reward
    adapter = dict(doc.get("adapter", {}))
    for k in ADAPTER_FLAGS:
        if given.get(k) is not None:
            adapter[k] = given[k]
    hp = dict(doc.get(train["algo"], {}))
    for item in given.get("hp") or []:
        k, _, v = item.partition("=")
        hp[k.strip()] = yaml.safe_load(v)
    curves = env.get("curves", ["circle"])
    curves = [curves] if isinstance(curves, str) else list(curves)
    scenario = train.get("scenario") or doc.get("scenario") or str(curves[0])
    for k in ("hp", "reward", "schedule", *ENV_FLAGS, *ADAPTER_FLAGS, "config"):
        train.pop(k, None)
    return {"scenario": scenario, "algo": train.pop("algo"), "seed": train.pop("seed"),
            "config_file": args.config, "env": env, "adapter": asdict(AdapterOptions(**adapter)),
            "hyperparameters": hp, "train": train}


class TrainingMetricsCallback(BaseCallback):
    """Logs means of the infos' `reward_<term>` keys and tracking facts over active robot slots."""

    def __init__(self) -> None:
        super().__init__()
        self._sums: dict[str, float] = {}
        self._n = 0
        self._dist = 0.0
        self._adm = 0
        self._tracked = 0  # robot-steps with tracking facts in their infos

    def _on_step(self) -> bool:
        batched = getattr(self.training_env, "last_terms", None)
        if batched:  # the batched form keeps the step's terms as arrays, not in infos
            self._n += len(next(iter(batched.values())))
            for k, v in batched.items():
                self._sums[k] = self._sums.get(k, 0.0) + float(v.sum())
            return True
        for info in self.locals["infos"]:
            if REWARD_INFO_KEYS[0] not in info:  # an empty slot, or infos="none"
                continue
            self._n += 1
            for term, key in zip(rewards.TERMS, REWARD_INFO_KEYS):
                self._sums[term] = self._sums.get(term, 0.0) + info[key]
            if "distance" in info:  # infos="full"
                self._tracked += 1
                self._dist += abs(info["distance"])
                self._adm += info["assigned"] >= 0
        return True

    def _on_rollout_end(self) -> None:
        if not self._n:
            return
        for k, v in self._sums.items():
            self.logger.record(f"reward_terms/{k}", v / self._n)
        if self._tracked:
            self.logger.record("tracking/abs_distance", self._dist / self._tracked)
            self.logger.record("tracking/admitted_fraction", self._adm / self._tracked)
        self._sums, self._n, self._dist, self._adm, self._tracked = {}, 0, 0.0, 0, 0


class CheckpointCallback(BaseCallback):
    """Saves checkpoints/model_<steps>.zip every `minutes` of wall clock (and model.zip, the
    latest) and every `steps` timesteps, so a run stopped at any time can be evaluated."""

    def __init__(self, run_dir: Path, minutes: float, steps: int) -> None:
        super().__init__()
        self.run_dir = run_dir
        self.seconds = 60.0 * minutes
        self.steps = steps
        self._last_time = time.time()
        self._last_steps = 0

    def _on_step(self) -> bool:
        due_time = self.seconds > 0 and time.time() - self._last_time >= self.seconds
        due_steps = self.steps > 0 and self.num_timesteps - self._last_steps >= self.steps
        if due_time or due_steps:
            self.save()
        return True

    def save(self) -> None:
        ckpt = self.run_dir / "checkpoints"
        ckpt.mkdir(parents=True, exist_ok=True)
        self.model.save(ckpt / f"model_{self.num_timesteps}.zip")
        self.model.save(self.run_dir / "model.zip")
        self._last_time = time.time()
        self._last_steps = self.num_timesteps


class TimeLimitCallback(BaseCallback):
    """Stops `learn` after `minutes` of wall clock (the run then saves as usual)."""

    def __init__(self, minutes: float) -> None:
        super().__init__()
        self.deadline = time.time() + 60.0 * minutes

    def _on_step(self) -> bool:
        return time.time() < self.deadline


class EvalMetricsCallback(BaseCallback):
    """Every `every` timesteps, runs the current policy on fixed seeds (`training.evaluate`)
    and logs the `curve_env.metrics` numbers as eval/<key>; rows also go to eval.csv."""

    KEYS = ("curve_distance_mean", "curve_distance_max", "spacing_min_ratio", "speed_error",
            "contacts", "min_separation", "return_mean")

    def __init__(self, run_dir: Path, config: dict, every: int, episodes: int, seconds: float,
                 settle: float, seed: int) -> None:
        super().__init__()
        self.run_dir, self.config, self.every = run_dir, config, every
        self.episodes, self.seconds, self.settle, self.seed = episodes, seconds, settle, seed
        self._next = every
        self._reference: dict | None = None

    def _grid(self):
        from training.evaluate import episode_grid

        env = self.config["env"]
        curves = env.get("curves", ["circle"])
        curves = [curves] if isinstance(curves, str) else list(curves)
        return episode_grid(curves[:1], [int(env.get("n_robots", 6))], self.episodes, self.seed)

    def _run(self, policy) -> dict:
        from training.evaluate import aggregate, env_config_for, run_episode

        eps = []
        for curve, n, seed in self._grid():
            cfg = env_config_for(self.config["env"], curve, n, self.seconds)
            eps.append(run_episode(policy, cfg, seed, self.settle)[0])
        return aggregate(eps)[0]

    def _on_step(self) -> bool:
        if self.every > 0 and self.num_timesteps >= self._next:
            self._next += self.every
            self.evaluate()
        return True

    def evaluate(self) -> None:
        from training.policies import load_policy

        if self._reference is None and self.config["adapter"]["comms"] == "reference":
            self._reference = self._run(load_policy("reference"))
        m = self._run(_LivePolicy(self.model, self.config))
        row = {"timesteps": self.num_timesteps, "time": round(time.time(), 1)}
        for k in self.KEYS:
            if m.get(k) is not None:
                self.logger.record(f"eval/{k}", m[k])
            row[k] = m.get(k)
            if self._reference is not None:
                row[f"reference_{k}"] = self._reference.get(k)
        path = self.run_dir / "eval.csv"
        new = not path.is_file()
        with path.open("a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(row))
            if new:
                w.writeheader()
            w.writerow(row)


class _LivePolicy:
    """The model being trained, wrapped like `training.policies.ModelPolicy`."""

    def __init__(self, model, config: dict) -> None:
        from training.policies import ModelPolicy

        self.name = "current"
        self._impl = ModelPolicy.__new__(ModelPolicy)
        self._impl.model = model
        self._impl.options = AdapterOptions(**config["adapter"])
        self._impl.name = self.name

    def reset(self, env, seed=None) -> None:
        self._impl.reset(env, seed)

    def __call__(self, obs):
        return self._impl(obs)


def make_vec_env(config: dict[str, Any], seed: int):
    """The training VecEnv: `CurveVecEnv` over the pymunk env, or with `train.batched` > 0 the
    batched form `BatchedCurveVecEnv` (same motion observation and action), which has no
    admission protocol, so the adapter must be the plain motion one."""
    train, opts = config["train"], AdapterOptions(**config["adapter"])
    arenas = int(train.get("batched") or 0)
    if arenas < 0:
        raise ValueError(f"batched must be a number of arenas >= 0, got {arenas}")
    if not arenas:
        return CurveVecEnv(config["env"], n_envs=int(train["n_envs"]), seed=seed, options=opts)
    if opts.learn_comms or opts.residual or opts.obs_mode != "motion":
        raise ValueError("batched training takes the motion observation and action only "
                         "(no learn_comms, no residual, obs_mode='motion')")
    from training.batched_vec_env import BatchedCurveVecEnv

    return BatchedCurveVecEnv(config["env"], n_arenas=arenas, seed=seed)


def main(argv: list[str] | None = None) -> Path:
    given = parse_given(Args, argv, __doc__.split("\n\n")[0])
    config = resolve(given)
    train = config["train"]
    torch.set_num_threads(int(train["torch_threads"]))
    seed = int(config["seed"])
    torch.manual_seed(seed)
    np.random.seed(seed)  # SB3 draws its own seeds from it only through set_random_seed
    run_dir = Path(train["run_dir"] or
                   f"runs/{config['scenario']}__{config['algo']}__{seed}__{int(time.time())}")
    run_dir.mkdir(parents=True, exist_ok=True)
    train["run_dir"] = str(run_dir)

    venv = make_vec_env(config, seed)
    config["env_resolved"] = {"max_robots": getattr(venv, "n_slots", None), "num_envs": venv.num_envs,
                              "observation_dim": int(venv.observation_space.shape[0]),
                              "action_dim": int(venv.action_space.shape[0])}
    config["observation"] = venv.transform.describe()  # what the policy's input is made of
    config["argv"] = list(sys.argv[1:] if argv is None else argv)
    (run_dir / "config.json").write_text(json.dumps(config, indent=1, default=str))

    algo_cls = ALGOS[config["algo"]]
    hp = dict(config["hyperparameters"])
    if "policy_kwargs" in hp and isinstance(hp["policy_kwargs"], dict):
        hp["policy_kwargs"] = dict(hp["policy_kwargs"])
    model = algo_cls("MlpPolicy", venv, seed=seed, device="cpu", verbose=int(train["verbose"]), **hp)
    model.set_logger(configure(str(run_dir), ["csv", "tensorboard"] +
                               (["stdout"] if int(train["verbose"]) else [])))
    ckpt = CheckpointCallback(run_dir, float(train["checkpoint_minutes"]), int(train["checkpoint_steps"]))
    callbacks = [TrainingMetricsCallback(), ckpt]
    if float(train["max_minutes"]) > 0:
        callbacks.append(TimeLimitCallback(float(train["max_minutes"])))
    if int(train["eval_every"]) > 0:
        callbacks.append(EvalMetricsCallback(run_dir, config, int(train["eval_every"]),
                                             int(train["eval_episodes"]), float(train["eval_seconds"]),
                                             float(train["eval_settle"]), int(train["eval_seed"])))
    t0 = time.time()
    model.learn(total_timesteps=int(train["total_timesteps"]), callback=CallbackList(callbacks),
                progress_bar=bool(train["progress_bar"]))
    model.save(run_dir / "model.zip")
    print(f"trained {model.num_timesteps} timesteps in {time.time() - t0:.0f} s -> {run_dir}")
    venv.close()
    return run_dir


if __name__ == "__main__":
    main()
