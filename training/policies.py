"""Policies by name for evaluation: `reference`, `random`, `zero`, or a saved SB3 model.

Every policy has the same two calls, so evaluation treats them alike:

```python
pol = load_policy("runs/circle__ppo__0__1700000000/model.zip")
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

Security: an SB3 `.zip` holds pickled Python objects (cloudpickle), and loading one can run
arbitrary code. Load models only from sources you trust.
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

    Loading the `.zip` unpickles Python objects: only load models you trust.
    """

    def __init__(self, path: str | Path, name: str | None = None) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise ValueError(f"model file {str(self.path)!r} does not exist")
        self.config = find_run_config(self.path)
        self.options = AdapterOptions(**self.config.get("adapter", {}))
        self.name = name or model_name(self.path)
        algo = self.config.get("algo", "ppo")
        self.model = load_model(self.path, algo)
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


def load_model(path: str | Path, algo: str):
    """`PPO.load` / `SAC.load` on CPU. Unpickles the file: only for trusted models."""
    from stable_baselines3 import PPO, SAC

    classes = {"ppo": PPO, "sac": SAC}
    if algo not in classes:
        raise ValueError(f"algo must be one of {sorted(classes)}, got {algo!r}")
    return classes[algo].load(str(path), device="cpu")


def find_run_config(model_path: Path) -> dict[str, Any]:
    """The run's `config.json`, next to the model or one level up (checkpoints/)."""
    for d in (model_path.parent, model_path.parent.parent):
        cfg = d / "config.json"
        if cfg.is_file():
            return json.loads(cfg.read_text())
    raise ValueError(
        f"no config.json next to {str(model_path)!r} or in its parent: it holds the adapter "
        "options (observation mode, comms, residual) the model was trained with"
    )


def model_name(path: Path) -> str:
    """A short printed name: the run directory, plus the file stem if it is not `model`."""
    run = path.parent.parent if path.parent.name == "checkpoints" else path.parent
    stem = path.stem
    return run.name if stem == "model" else f"{run.name}/{stem}"


def load_policy(spec: str, comms: str = "reference", preset: str = "epuck"):
    """A policy from a name in `BUILTIN` or a model path (see the module docstring)."""
    if spec == "reference":
        return CommsPolicy("reference", "reference", "reference", preset)
    if spec in ("random", "zero"):
        return CommsPolicy(spec, spec, comms, preset)
    if (Path(spec) / "rllib_checkpoint.json").is_file():
        from training.rllib_env import RLlibPolicy  # needs the rllib extra (its own venv)

        return RLlibPolicy(spec)
    if spec.endswith(".zip") or Path(spec).is_file():
        return ModelPolicy(spec)
    raise ValueError(f"policy must be one of {BUILTIN}, a model .zip or an RLlib checkpoint "
                     f"folder, got {spec!r}")
