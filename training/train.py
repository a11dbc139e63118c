"""Train one policy shared by all robots with Stable-Baselines3: `python -m training.train`.

```bash
python -m training.train --config circle --algo ppo \
    --total-timesteps 2000000 --seed 0            # -> runs/circle__ppo__0__<time>/
python -m training.train --algo sac --total-timesteps 5000 --run-dir /tmp/sac --robots 4
python -m training.train --resume runs/circle__ppo__0__<time>   # after a kill, SIGINT or SIGTERM
```

Reads top to bottom: arguments (defaults < `--config` YAML, by name or path < flags), the env
adapter (`training.vec_env.CurveVecEnv`: one SB3 env index per robot slot, so the network is
shared by all robots), the algorithm, callbacks, `learn`, save. A run directory holds

| file | what |
|---|---|
| `config.json` | the resolved configuration (env, adapter, algorithm hyperparameters, seed) the policy architecture (`policy`: what `training.policies` rebuilds a model from) and `observation`: the selection and scales `ObsTransform` applies |
| `model.zip` | the final model, also rewritten at every checkpoint (latest) |
| `checkpoints/model_<steps>.zip` | checkpoints every `--checkpoint-minutes` and every `--checkpoint-steps` (at the next rollout boundary), on SIGINT/SIGTERM, at the end |
| `checkpoints/model_<steps>.state.json` | what `--resume` needs beyond the zip (`training.checkpoint`) |
| `progress.csv`, `events.out.tfevents.*` | SB3 logger: CSV and TensorBoard (`tensorboard --logdir runs`) |
| `eval.csv` | periodic evaluation: tracking metrics of the current policy on fixed seeds |

TensorBoard scalars beyond SB3's own: `reward_terms/<term>` (mean per robot-step of each
unweighted reward term), `tracking/abs_distance`, `tracking/admitted_fraction` (from training
steps), and `eval/<metric>` (`curve_env.metrics` keys, every `--eval-every` steps).

`--resume RUN_DIR` continues a stopped run from its latest checkpoint with the run's own
config.json (the only flags it takes are --progress-bar, --verbose, --torch-threads and
--max-minutes) up to its `--total-timesteps`; nothing of a checkpoint is unpickled. SIGINT or
SIGTERM stop the run at the next env step, write a checkpoint and exit with status 128 + signal.
Every bad argument ends in `error: ...` and exit status 2 before any training.
"""

from __future__ import annotations

import csv
import inspect
import json
import os
import shutil
import signal
import sys
import threading
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Self

import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

from curve_env import rewards
from curve_env.env import REWARD_INFO_KEYS
from training import checkpoint
from training.cli import (
    check_float,
    check_int,
    check_output_dir,
    check_sections,
    fail,
    flag,
    parse_given,
)
from training.configs import load_config
from training.model_files import policy_spec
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
    """reward weight override NAME=VALUE (repeatable; names: the registered terms, curve_env.rewards)"""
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
    """train on this many arenas of the batched env (training.batched_vec_env, the whole task,
    physics 'disc' unless the env config names one) instead of n_envs copies of the env (0:
    off); same observations, actions and rewards (evaluation stays in the env of the config)"""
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
    resume: str | None = None
    """continue the run in this directory from its latest checkpoint (see the module docstring)"""


ENV_FLAGS = {"curves": "curves", "robots": "n_robots", "max_robots": "max_robots",
             "actuation": "actuation", "max_cycles": "max_cycles"}
ADAPTER_FLAGS = ("learn_comms", "residual", "residual_scale", "obs_mode", "comms")


RESUME_FLAGS = ("progress_bar", "verbose", "torch_threads", "max_minutes")
"""flags `--resume` takes: they change how a run is watched or bounded, not what it learns"""

LIMITS = {"total_timesteps": (1, 10**12), "n_envs": (1, 1024), "batched": (0, 1 << 16),
          "checkpoint_steps": (0, 10**12), "eval_every": (0, 10**12), "eval_episodes": (1, 10**4),
          "eval_seed": (0, 2**32 - 10**4 - 1), "torch_threads": (1, 1024), "verbose": (0, 2)}
"""[lo, hi] of the integer train settings"""
FLOAT_LIMITS = {"max_minutes": (0.0, 1e7), "checkpoint_minutes": (0.0, 1e7),
                "eval_settle": (0.0, 1e5)}
"""[lo, hi] of the real-valued train settings [min] or [s]"""
RESERVED_HP = ("self", "policy", "env", "seed", "device", "verbose", "tensorboard_log",
               "_init_setup_model")
"""algorithm arguments the script sets itself"""


def _pairs(name: str, items: list[str] | None) -> list[tuple[str, str]]:
    out = []
    for item in items or []:
        k, eq, v = item.partition("=")
        if not eq or not k.strip():
            raise ValueError(f"{flag(name)} takes NAME=VALUE, got {item!r}")
        out.append((k.strip(), v))
    return out


def resolve(given: dict[str, Any]) -> dict[str, Any]:
    """The run configuration: Args defaults < YAML config < command-line flags.

    Raises ValueError naming the flag or config entry for anything malformed or out of range.
    """
    import yaml

    args = Args(**given)
    doc = check_sections("config", args.config, load_config(args.config)) if args.config else {}
    names = {f.name for f in fields(Args)}
    unknown = sorted(set(doc.get("train", {})) - names)
    if unknown:
        raise ValueError(f"--config {args.config!r}: unknown train settings {unknown}")
    train = {**{f.name: getattr(Args(), f.name) for f in fields(Args)}, **doc.get("train", {}), **given}
    if train["algo"] not in ALGOS:
        raise ValueError(f"--algo must be one of {sorted(ALGOS)}, got {train['algo']!r}")
    env = dict(doc.get("env", {}))
    for name, key in ENV_FLAGS.items():
        if given.get(name) is not None:
            env[key] = given[name]
    if given.get("schedule"):
        try:
            env["schedule"] = json.loads(given["schedule"])
        except ValueError as e:
            raise ValueError(f"--schedule is not valid JSON ({e})") from None
    reward = dict(env.get("reward", {}))
    for k, v in _pairs("reward", given.get("reward")):
        try:
            reward[k] = float(v)
        except ValueError:
            raise ValueError(f"--reward {k}={v!r}: the weight must be a number") from None
    if reward:
        env["reward"] = reward
    adapter = dict(doc.get("adapter", {}))
    for k in ADAPTER_FLAGS:
        if given.get(k) is not None:
            adapter[k] = given[k]
    try:
        adapter = asdict(AdapterOptions(**adapter))
    except TypeError as e:
        raise ValueError(f"adapter options: {e}") from None
    hp = dict(doc.get(train["algo"], {}))
    for k, v in _pairs("hp", given.get("hp")):
        try:
            hp[k] = yaml.safe_load(v)
        except yaml.YAMLError as e:
            raise ValueError(f"--hp {k}={v!r} is not a YAML value ({e})") from None
    _check_hyperparameters(train["algo"], hp)
    curves = env.get("curves", ["circle"])
    if not (isinstance(curves, str) or (isinstance(curves, list) and curves)):
        raise ValueError(f"env curves must be a curve name or a non-empty list, got {curves!r}")
    curves = [curves] if isinstance(curves, str) else curves
    scenario = train.get("scenario") or doc.get("scenario") or str(curves[0])
    if not isinstance(scenario, str):
        raise ValueError(f"scenario must be a string, got {scenario!r}")
    for k in ("hp", "reward", "schedule", *ENV_FLAGS, *ADAPTER_FLAGS, "config", "resume"):
        train.pop(k, None)
    seed = check_int("seed", train.pop("seed"), 0, 2**32 - 1)
    _check_train(train)
    return {"scenario": scenario, "algo": train.pop("algo"), "seed": seed,
            "config_file": args.config, "env": env, "adapter": adapter,
            "hyperparameters": hp, "train": train}


def _check_train(train: dict[str, Any]) -> None:
    for name, (lo, hi) in LIMITS.items():
        check_int(name, train[name], lo, hi)
    for name, (lo, hi) in FLOAT_LIMITS.items():
        check_float(name, train[name], lo, hi)
    check_float("eval_seconds", train["eval_seconds"], 0.0, 1e5, open_low=True)
    if train["eval_every"] and train["eval_settle"] >= train["eval_seconds"]:
        raise ValueError(f"--eval-settle ({train['eval_settle']}) must be shorter than "
                         f"--eval-seconds ({train['eval_seconds']})")
    if not isinstance(train["progress_bar"], bool):
        raise ValueError(f"--progress-bar must be true or false, got {train['progress_bar']!r}")
    for name in ("scenario", "run_dir"):
        if train[name] is not None and not isinstance(train[name], str):
            raise ValueError(f"{flag(name)} must be a string, got {train[name]!r}")


HP_INT_LIMITS = {"n_steps": (1, 10**7), "batch_size": (1, 10**8), "n_epochs": (1, 10**4),
                 "buffer_size": (1, 10**8), "learning_starts": (0, 10**12),
                 "train_freq": (1, 10**7), "gradient_steps": (-1, 10**6),
                 "target_update_interval": (1, 10**7), "stats_window_size": (1, 10**6)}
"""[lo, hi] of the integer hyperparameters (SB3 checks some of them with `assert` only)"""
HP_FLOAT_LIMITS = {"gamma": (0.0, 1.0), "gae_lambda": (0.0, 1.0), "tau": (0.0, 1.0),
                   "vf_coef": (0.0, 1e6), "max_grad_norm": (0.0, 1e12)}
"""[lo, hi] of the real-valued hyperparameters given as plain numbers"""
MAX_BUFFER_FRACTION = 0.5
"""largest share of the machine's RAM the rollout or replay buffer may take"""


def _check_hyperparameters(algo: str, hp: dict[str, Any]) -> None:
    accepted = set(inspect.signature(ALGOS[algo].__init__).parameters) - set(RESERVED_HP)
    unknown = sorted(set(hp) - accepted)
    if unknown:
        raise ValueError(f"unknown {algo} hyperparameters {unknown} (--hp / the config's "
                         f"'{algo}' section); accepted: {sorted(accepted)}")
    if not isinstance(hp.get("policy_kwargs", {}), dict):
        raise ValueError(f"hyperparameter policy_kwargs must be a mapping, got {hp['policy_kwargs']!r}")
    for name, (lo, hi) in HP_INT_LIMITS.items():
        if name in hp:
            check_int(f"hp {name}", hp[name], lo, hi)
    for name, (lo, hi) in HP_FLOAT_LIMITS.items():
        if name in hp:
            check_float(f"hp {name}", hp[name], lo, hi)
    for name in ("learning_rate", "clip_range"):  # also a schedule name or callable in SB3
        if isinstance(hp.get(name), (int, float)):
            check_float(f"hp {name}", hp[name], 0.0, 1e3, open_low=True)


def _check_buffer_memory(config: dict[str, Any], venv) -> None:
    """Refuse a rollout / replay buffer larger than `MAX_BUFFER_FRACTION` of the RAM."""
    hp = config["hyperparameters"]
    row = 4 * (2 * int(np.prod(venv.observation_space.shape)) + int(venv.action_space.shape[0]) + 6)
    if config["algo"] == "ppo":
        name, rows = "n_steps", int(hp.get("n_steps", 2048)) * venv.num_envs
    else:  # SB3 keeps buffer_size rows, at least one per env
        name, rows = "buffer_size", max(int(hp.get("buffer_size", 1_000_000)), venv.num_envs)
    ram = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if rows * row > MAX_BUFFER_FRACTION * ram:
        raise ValueError(f"--hp {name}={hp.get(name, 'default')}: the buffer would take "
                         f"{rows * row / 2**30:.1f} GiB of {ram / 2**30:.1f} GiB RAM")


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


class StopRequest:
    """SIGINT / SIGTERM set a flag that `CheckpointCallback` reads at the next env step (a
    handler must not save a model itself: it may interrupt a half-done update). A second
    signal of the same kind acts as it would without this handler."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> Self:
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)

    def _handle(self, signum: int, frame) -> None:
        self.signum = signum
        signal.signal(signum, self._previous[signum])


class CheckpointCallback(BaseCallback):
    """Saves a resumable checkpoint (`training.checkpoint`) at the first rollout boundary after
    every `minutes` of wall clock and every `steps` timesteps, and rewrites model.zip (the
    latest); stops `learn` at the next step once `stop` holds a signal. `finish` saves the
    final one, so a run stopped at any time can be evaluated and resumed."""

    def __init__(self, run_dir: Path, minutes: float, steps: int, stop: StopRequest,
                 start_steps: int = 0) -> None:
        super().__init__()
        self.run_dir = run_dir
        self.seconds = 60.0 * minutes
        self.steps = steps
        self.stop = stop
        self._last_time = time.time()
        self._last_steps = start_steps
        self._boundary: checkpoint.Boundary | None = None
        self._in_rollout = False

    def _on_rollout_start(self) -> None:
        self._boundary = checkpoint.Boundary(self.model)
        self._in_rollout = True
        due_time = self.seconds > 0 and time.time() - self._last_time >= self.seconds
        due_steps = self.steps > 0 and self.num_timesteps - self._last_steps >= self.steps
        if due_time or due_steps:
            self.save(self._boundary)

    def _on_step(self) -> bool:
        return self.stop.signum is None

    def _on_rollout_end(self) -> None:  # SB3 skips it when a callback stopped the rollout
        self._in_rollout = False

    def save(self, at: checkpoint.Boundary) -> Path:
        state = checkpoint.save(self.model, self.run_dir, at)
        latest, tmp = self.run_dir / "model.zip", self.run_dir / ".tmp_model.zip"
        shutil.copyfile(state.parent / f"model_{at.steps}.zip", tmp)
        os.replace(tmp, latest)
        self._last_time = time.time()
        self._last_steps = at.steps
        return state

    def finish(self) -> Path:
        """The checkpoint at the end of `learn`: of the last rollout's start if it stopped
        mid-rollout (its weights are unchanged since), else of now."""
        return self.save(self._boundary if self._in_rollout else checkpoint.Boundary(self.model))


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
                 settle: float, seed: int, start_steps: int = 0) -> None:
        super().__init__()
        self.run_dir, self.config, self.every = run_dir, config, every
        self.episodes, self.seconds, self.settle, self.seed = episodes, seconds, settle, seed
        self._next = every * (start_steps // every + 1)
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
    """The training VecEnv: `CurveVecEnv` over `n_envs` copies of the env, or with
    `train.batched` > 0 `BatchedCurveVecEnv` over that many arenas of the batched env (the
    same observations, actions, rewards and infos per robot slot)."""
    train, opts = config["train"], AdapterOptions(**config["adapter"])
    arenas = int(train.get("batched") or 0)
    if arenas < 0:
        raise ValueError(f"batched must be a number of arenas >= 0, got {arenas}")
    if not arenas:
        return CurveVecEnv(config["env"], n_envs=int(train["n_envs"]), seed=seed, options=opts)
    from training.batched_vec_env import BatchedCurveVecEnv

    return BatchedCurveVecEnv(config["env"], n_arenas=arenas, seed=seed, options=opts)


@dataclass
class Run:
    """A run ready to train: what `prepare` built and `execute` drives."""

    config: dict[str, Any]
    run_dir: Path
    venv: Any
    model: Any
    stop: StopRequest
    checkpoints: CheckpointCallback
    callbacks: list[BaseCallback]
    remaining: int
    """timesteps still to train (total minus those of the checkpoint resumed from)"""


def main(argv: list[str] | None = None) -> Path:
    """The command line: validate, train, save. Bad input: `error: ...` and exit status 2;
    stopped by a signal: exit status 128 + signal after the checkpoint is written."""
    given = parse_given(Args, argv, __doc__.split("\n\n")[0])
    try:
        run = prepare(given, argv)
    except ValueError as e:
        fail(str(e))
    return execute(run)


def prepare(given: dict[str, Any], argv: list[str] | None = None) -> Run:
    """Everything before `learn`: the configuration (new, or a resumed run's), the env, the
    model (restored from the latest checkpoint when resuming), logger and callbacks.

    Raises ValueError for any bad input, before anything is written.
    """
    if given.get("resume") is not None:
        config, run_dir, state_path, state = _resumed_config(given)
    else:
        config = resolve(given)
        run_dir = Path(config["train"]["run_dir"] or f"runs/{config['scenario']}__{config['algo']}"
                       f"__{config['seed']}__{int(time.time())}")
        check_output_dir("run_dir", str(run_dir))
        if (run_dir / "config.json").exists():
            raise ValueError(f"--run-dir {str(run_dir)!r} already holds a run: continue it with "
                             f"--resume {str(run_dir)!r} or choose another directory")
        state_path = state = None
    train = config["train"]
    torch.set_num_threads(int(train["torch_threads"]))
    seed = int(config["seed"])
    torch.manual_seed(seed)
    np.random.seed(seed)  # SB3 draws its own seeds from it only through set_random_seed
    venv = make_vec_env(config, seed)
    try:
        _check_buffer_memory(config, venv)
    except ValueError:
        venv.close()
        raise
    algo_cls = ALGOS[config["algo"]]
    hp = dict(config["hyperparameters"])
    if "policy_kwargs" in hp:
        hp["policy_kwargs"] = dict(hp["policy_kwargs"])
    try:
        model = algo_cls("MlpPolicy", venv, seed=seed, device="cpu", verbose=int(train["verbose"]), **hp)
    except (TypeError, ValueError, KeyError, AssertionError) as e:  # SB3 asserts on some values
        venv.close()
        raise ValueError(f"{config['algo']} hyperparameters {config['hyperparameters']}: "
                         f"{type(e).__name__}: {e}") from None
    stdout = ["stdout"] if int(train["verbose"]) else []
    start = 0
    if state is None:
        run_dir.mkdir(parents=True, exist_ok=True)
        train["run_dir"] = str(run_dir)
        config["env_resolved"] = {"max_robots": getattr(venv, "n_slots", None),
                                  "physics": venv.env_config.get("physics", "pymunk"),
                                  "num_envs": venv.num_envs,
                                  "observation_dim": int(venv.observation_space.shape[0]),
                                  "action_dim": int(venv.action_space.shape[0])}
        config["observation"] = venv.transform.describe()  # what the policy's input is made of
        config["policy"] = policy_spec(model)
        config["argv"] = list(sys.argv[1:] if argv is None else argv)
        (run_dir / "config.json").write_text(json.dumps(config, indent=1, default=str))
        model.set_logger(checkpoint.new_logger(run_dir, bool(stdout)))
    else:
        start = int(state["num_timesteps"])
        checkpoint.restore(model, state_path, state)
        venv.seed(checkpoint.resume_seed(seed, start))
        checkpoint.truncate_csv(run_dir / "eval.csv", "timesteps", start)
        model.set_logger(checkpoint.resumed_logger(run_dir, start, bool(stdout)))
        checkpoint.restore_log(model, state)
    stop = StopRequest()
    ckpt = CheckpointCallback(run_dir, float(train["checkpoint_minutes"]),
                              int(train["checkpoint_steps"]), stop, start)
    callbacks: list[BaseCallback] = [TrainingMetricsCallback(), ckpt]
    if float(train["max_minutes"]) > 0:
        callbacks.append(TimeLimitCallback(float(train["max_minutes"])))
    if int(train["eval_every"]) > 0:
        callbacks.append(EvalMetricsCallback(run_dir, config, int(train["eval_every"]),
                                             int(train["eval_episodes"]), float(train["eval_seconds"]),
                                             float(train["eval_settle"]), int(train["eval_seed"]),
                                             start))
    return Run(config, run_dir, venv, model, stop, ckpt, callbacks,
               int(train["total_timesteps"]) - start)


def _resumed_config(given: dict[str, Any]) -> tuple[dict, Path, Path, dict]:
    """(config, run dir, latest checkpoint's state path, state) of `--resume RUN_DIR`."""
    run_dir = Path(given["resume"])
    if not (run_dir / "config.json").is_file():
        raise ValueError(f"--resume {str(run_dir)!r} is not a run directory (no config.json)")
    try:
        config = json.loads((run_dir / "config.json").read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ValueError(f"--resume: {str(run_dir / 'config.json')!r} is not valid JSON ({e})") from None
    if not isinstance(config, dict) or not {"algo", "seed", "train", "policy"} <= set(config):
        raise ValueError(f"--resume: {str(run_dir / 'config.json')!r} is not a training.train config")
    recorded = config.get("argv", [])
    same_dir = given.get("run_dir") is not None and Path(given["run_dir"]).resolve() == run_dir.resolve()
    conflicts = [flag(k) for k in given if k != "resume" and k not in RESUME_FLAGS
                 and not (k == "run_dir" and same_dir)]
    if conflicts:
        raise ValueError(f"--resume continues the run with its own config.json; it takes only "
                         f"{', '.join(flag(k) for k in RESUME_FLAGS)}, got {', '.join(conflicts)} "
                         f"(the run was started with: {' '.join(recorded)})")
    train = config["train"]
    train.update({k: given[k] for k in RESUME_FLAGS if k in given})
    _check_train(train)
    check_output_dir("resume", str(run_dir))
    state_path, state = checkpoint.latest(run_dir)
    if int(state["num_timesteps"]) >= int(train["total_timesteps"]):
        raise ValueError(f"--resume {str(run_dir)!r}: the run is complete ({state['num_timesteps']} "
                         f"of --total-timesteps {train['total_timesteps']})")
    train["run_dir"] = str(run_dir)
    return config, run_dir, state_path, state


def execute(run: Run) -> Path:
    """`learn` up to the run's total timesteps, then the final checkpoint and model.zip."""
    model, train = run.model, run.config["train"]
    t0 = time.time()
    with run.stop:
        model.learn(total_timesteps=run.remaining, callback=CallbackList(run.callbacks),
                    progress_bar=bool(train["progress_bar"]), reset_num_timesteps=False)
        state = run.checkpoints.finish()
    run.venv.close()
    steps = int(json.loads(state.read_text())["num_timesteps"])
    print(f"trained to {steps} timesteps in {time.time() - t0:.0f} s -> {run.run_dir}")
    if run.stop.signum is not None:
        name = signal.Signals(run.stop.signum).name
        print(f"stopped by {name}: checkpoint {state.name} written; continue with "
              f"python -m training.train --resume {run.run_dir}", file=sys.stderr)
        raise SystemExit(128 + run.stop.signum)
    return run.run_dir


if __name__ == "__main__":
    main()
