"""Policies by name for evaluation: `reference`, `random`, `zero`, or a saved SB3 model.

Every policy has the same two calls, so evaluation treats them alike:

```python
pol = load_policy("runs/circle__ppo__0__1700000000/model.zip")   # trust=False: no unpickling
pol.reset(env, seed=0)           # at the start of each episode
actions = pol(obs)               # obs: agent -> observation; returns agent -> Box(9) action
```

| name | motion | communication (admission protocol) |
|---|---|---|
| `reference` | the paper's controller (`baselines.ReferencePolicy`) | the reference's |
| `random` | uniform in [-1, 1]^2, seeded per episode | the reference's (`comms`) |
| `zero` | (0, 0): stand still | the reference's (`comms`) |
| a `.zip` path | the trained model (deterministic) | as in its training run |
| an RLlib checkpoint folder | `training.rllib_env.RLlibPolicy` (in the rllib venv) | as in its training run |

`random` and `zero` keep the reference's messages so that they face the same admission protocol
as a motion-only learner; pass `comms="none"` to silence them.

Loading a `.zip` never unpickles by default: an SB3 zip's `data` entry holds cloudpickle, which
can run arbitrary code, so the policy is rebuilt from the run's `config.json` (its `policy`
entry, written by `training.train`: algo, spaces, net_arch, activation; older runs: the env,
adapter and hyperparameters it records) and only the weights are read, with
`torch.load(weights_only=True)` (`training.model_files`). `trust=True` (`--trust-model` in
`training.evaluate`) uses SB3's own `load`, which unpickles; it is the only way to load a foreign
SB3 zip that has no curve_env `config.json`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from training.vec_env import AdapterOptions, ObsTransform, compose_actions, make_comms

BUILTIN = ("reference", "random", "zero")


class CommsPolicy:
    """Motion from a rule, messages from a comms source (see `make_comms`)."""

    def __init__(self, name: str, motion: str, comms: str = "reference", preset: str = "epuck") -> None:
        self.name = name
        self.motion = motion
        self.comms_name = comms
        self.preset = preset
        self._comms = None
        self._rng = np.random.default_rng(0)

    def reset(self, env, seed: int | None = None) -> None:
        self._comms = make_comms(env, self.comms_name, self.preset)
        self._comms.reset()
        self._rng = np.random.default_rng(seed)

    def __call__(self, obs: dict[str, NDArray]) -> dict[str, NDArray]:
        if not obs:
            return {}
        base = self._comms(obs)
        out = {}
        for a in obs:
            act = np.array(base[a], dtype=np.float32)
            if self.motion == "random":
                act[:2] = self._rng.uniform(-1.0, 1.0, size=2)
            elif self.motion == "zero":
                act[:2] = 0.0
            out[a] = act
        return out


class ModelPolicy:
    """A trained SB3 model driving the env through the adapter options of its run.

    `trust=False` (default) rebuilds the policy from the run's config.json and reads only its
    weights; `trust=True` unpickles the zip with SB3's `load` (see the module docstring).
    Raises ValueError for a missing, corrupt or mismatching model or config.
    """

    def __init__(self, path: str | Path, name: str | None = None, trust: bool = False) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise ValueError(f"model file {str(self.path)!r} does not exist or is not a file")
        self.config = find_run_config(self.path, required=not trust)
        try:
            self.options = AdapterOptions(**self.config.get("adapter", {}))
            self.options.validate()
        except TypeError as e:
            raise ValueError(f"config.json of {str(self.path)!r}: bad adapter options ({e})") from None
        self.name = name or model_name(self.path)
        self.model = load_model(self.path, self.config, trust)
        self._transform: ObsTransform | None = None
        self._comms = None

    def reset(self, env, seed: int | None = None) -> None:
        self._transform, self._comms = prepare_episode(
            env, self.options, self.model.observation_space.shape, f"model {self.name!r}")

    def __call__(self, obs: dict[str, NDArray]) -> dict[str, NDArray]:
        if not obs:
            return {}
        names = list(obs)
        x = self._transform(np.stack([obs[a] for a in names]))
        learned, _ = self.model.predict(x, deterministic=True)
        base = reference_actions(self._comms, obs, names)
        full = compose_actions(self.options, learned, base).astype(np.float32)
        return {a: full[r] for r, a in enumerate(names)}


def prepare_episode(env, options: AdapterOptions | None, expected: tuple, what: str):
    """(observation transform, reset comms source or None) for a learned policy on `env`.

    Raises ValueError when the env's observations do not have the `expected` shape of `what`.
    """
    transform = ObsTransform.for_env(env, "full" if options is None else options.obs_mode)
    if (transform.size,) != tuple(expected):
        raise ValueError(
            f"{what} expects observations of shape {expected}, but this env "
            f"gives {(transform.size,)} (different neighbours/preview/curve slots?)"
        )
    comms = None
    if options is not None and options.needs_base:
        comms = make_comms(env, options.comms, options.reference_preset)
        comms.reset()
    return transform, comms


def reference_actions(comms, obs: dict[str, NDArray], names: list[str]) -> NDArray | None:
    """(n, 9) actions of the comms source for `names`, or None without one."""
    if comms is None:
        return None
    ref = comms(obs)
    return np.stack([np.asarray(ref[a], dtype=np.float64) for a in names])


def load_model(path: str | Path, config: dict[str, Any], trust: bool = False):
    """The model of `path` on CPU, something with `predict` and `observation_space`.

    Untrusted (default): the SB3 policy `policy_spec_of(config)` describes, weights from
    policy.pth with `torch.load(weights_only=True)`, never unpickling. Trusted: `PPO.load` /
    `SAC.load` (unpickles the zip's `data`: only for files you trust).
    """
    from training.model_files import load_policy_weights, zip_members

    if not trust:
        return load_policy_weights(Path(path), policy_spec_of(config))
    from stable_baselines3 import PPO, SAC

    classes = {"ppo": PPO, "sac": SAC}
    algo = config.get("algo", "ppo")
    if algo not in classes:
        raise ValueError(f"algo must be one of {sorted(classes)}, got {algo!r}")
    if "data" not in zip_members(Path(path)):
        raise ValueError(f"model file {str(path)!r} has no 'data' entry: not an SB3 model")
    try:
        return classes[algo].load(str(path), device="cpu")
    except Exception as e:  # noqa: BLE001 -- SB3's load raises anything for a broken file
        raise ValueError(f"SB3 could not load {str(path)!r} as {algo}: "
                         f"{type(e).__name__}: {str(e)[:300]}") from None


def policy_spec_of(config: dict[str, Any]) -> dict[str, Any]:
    """The policy architecture a run's config.json records (`training.model_files.policy_spec`).

    Runs from before that entry existed: algo and policy_kwargs from the hyperparameters, the
    sizes from `env_resolved`, the action bounds [-1, 1] of `CurveVecEnv`, and unbounded
    observations (an MLP policy does not read the observation bounds, only their number).
    """
    if "policy" in config:
        return config["policy"]
    hp = config.get("hyperparameters", {})
    sizes = config.get("env_resolved", {})
    if not isinstance(hp, dict) or not isinstance(hp.get("policy_kwargs", {}), dict):
        raise ValueError("config.json: hyperparameters and their policy_kwargs must be mappings")
    if not isinstance(sizes, dict) or not all(isinstance(sizes.get(k), int)
                                              for k in ("observation_dim", "action_dim")):
        raise ValueError("config.json records neither the policy architecture ('policy') nor the "
                         "observation and action sizes ('env_resolved'); only --trust-model "
                         "(trust=True, which unpickles) can load this model")
    kwargs = dict(hp.get("policy_kwargs", {}))
    if "use_sde" in hp:
        kwargs["use_sde"] = hp["use_sde"]
    n_obs, n_act = sizes["observation_dim"], sizes["action_dim"]
    return {"algo": config.get("algo", "ppo"), "kwargs": kwargs,
            "observation_space": {"low": [-np.inf] * n_obs, "high": [np.inf] * n_obs,
                                  "dtype": "float32"},
            "action_space": {"low": [-1.0] * n_act, "high": [1.0] * n_act, "dtype": "float32"}}


def find_run_config(model_path: Path, required: bool = True) -> dict[str, Any]:
    """The run's `config.json`, next to the model or one level up (checkpoints/).

    Without one: ValueError if `required`, else {} (default adapter options).
    """
    for d in (model_path.parent, model_path.parent.parent):
        cfg = d / "config.json"
        if cfg.is_file():
            try:
                doc = json.loads(cfg.read_text())
            except (OSError, UnicodeDecodeError, ValueError) as e:
                raise ValueError(f"{str(cfg)!r} is not valid JSON ({e})") from None
            if not isinstance(doc, dict):
                raise ValueError(f"{str(cfg)!r} must hold a JSON object, got {type(doc).__name__}")
            return doc
    if not required:
        return {}
    raise ValueError(
        f"no config.json next to {str(model_path)!r} or in its parent: it holds the architecture "
        "and the adapter options (observation mode, comms, residual) the model was trained with; "
        "a foreign SB3 model loads only with --trust-model (trust=True), which unpickles it"
    )


def model_name(path: Path) -> str:
    """A short printed name: the run directory, plus the file stem if it is not `model`."""
    run = path.parent.parent if path.parent.name == "checkpoints" else path.parent
    stem = path.stem
    return run.name if stem == "model" else f"{run.name}/{stem}"


def load_policy(spec: str, comms: str = "reference", preset: str = "epuck", trust: bool = False):
    """A policy from a name in `BUILTIN` or a model path (see the module docstring); `trust`
    lets a model `.zip` be unpickled by SB3 (see `ModelPolicy`)."""
    if spec == "reference":
        return CommsPolicy("reference", "reference", "reference", preset)
    if spec in ("random", "zero"):
        return CommsPolicy(spec, spec, comms, preset)
    if (Path(spec) / "rllib_checkpoint.json").is_file():
        from training.rllib_env import RLlibPolicy  # needs the rllib extra (its own venv)

        return RLlibPolicy(spec)
    if spec.endswith(".zip") or Path(spec).is_file():
        return ModelPolicy(spec, trust=trust)
    raise ValueError(f"policy must be one of {BUILTIN}, a model .zip or an RLlib checkpoint "
                     f"folder, got {spec!r}")
