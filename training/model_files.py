"""SB3 model files without unpickling: the policy architecture as JSON, weights via `weights_only`.

An SB3 `.zip` holds a `data` JSON whose `:serialized:` entries are cloudpickle (loading them runs
arbitrary code) and `*.pth` members written by `torch.save` from state dicts (tensors only). This
module never reads `data`: the architecture comes from the run's `config.json` (`policy_spec`,
written by `training.train`), the weights from `torch.load(..., weights_only=True)`, whose
unpickler accepts tensors, containers and numbers only.

```python
spec = policy_spec(model)                        # JSON-able: algo, spaces, net_arch, activation
policy = build_policy(spec)                      # an untrained SB3 policy of that architecture
policy.load_state_dict(read_tensors(zip_path)["policy"])
```
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch

MAX_MEMBER_BYTES = 1 << 30
"""largest `.pth` member read from a zip [bytes] (a policy of 10^8 float32 parameters fits)"""
MAX_SPACE_SIZE = 1 << 20
"""largest observation or action vector a spec may declare"""

_CLASS_KEYS = ("activation_fn", "optimizer_class", "features_extractor_class")
"""policy kwargs whose values are classes, recorded by name"""


def _policy_classes() -> dict[str, type]:
    from stable_baselines3.ppo.policies import MlpPolicy as PPOMlp
    from stable_baselines3.sac.policies import MlpPolicy as SACMlp

    return {"ppo": PPOMlp, "sac": SACMlp}


def _allowed_class(key: str, name: str) -> type:
    """The class a recorded name stands for, from a fixed set of modules (never an import)."""
    from stable_baselines3.common import torch_layers

    if not isinstance(name, str):
        raise ValueError(f"policy kwarg {key} must be a class name, got {name!r}")
    module = {"activation_fn": torch.nn, "optimizer_class": torch.optim,
              "features_extractor_class": torch_layers}[key]
    base = {"activation_fn": torch.nn.Module, "optimizer_class": torch.optim.Optimizer,
            "features_extractor_class": torch_layers.BaseFeaturesExtractor}[key]
    cls = getattr(module, name, None)
    if not (isinstance(cls, type) and issubclass(cls, base)):
        raise ValueError(f"policy kwarg {key}={name!r} is not a class of {module.__name__}")
    return cls


def box_to_json(space: gymnasium.spaces.Box) -> dict[str, Any]:
    """A Box as {"low", "high", "dtype"} lists (float32 bounds survive the float round trip)."""
    return {"low": space.low.astype(float).tolist(), "high": space.high.astype(float).tolist(),
            "dtype": str(space.dtype)}


def box_from_json(doc: Any, what: str) -> gymnasium.spaces.Box:
    if not isinstance(doc, dict) or doc.get("dtype") not in ("float32", "float64"):
        raise ValueError(f"{what} must be {{'low': [...], 'high': [...], 'dtype': 'float32'}}")
    try:
        low = np.asarray(doc["low"], dtype=doc["dtype"])
        high = np.asarray(doc["high"], dtype=doc["dtype"])
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{what}: low/high must be lists of numbers ({e})") from None
    if low.ndim != 1 or low.shape != high.shape or not 0 < low.size <= MAX_SPACE_SIZE:
        raise ValueError(f"{what}: low and high must be vectors of one length in "
                         f"[1, {MAX_SPACE_SIZE}], got shapes {low.shape} and {high.shape}")
    if np.isnan(low).any() or np.isnan(high).any() or (low > high).any():
        raise ValueError(f"{what}: low must be <= high and neither NaN")
    return gymnasium.spaces.Box(low, high, dtype=doc["dtype"])


def policy_spec(model) -> dict[str, Any]:
    """What `build_policy` needs to rebuild `model`'s policy (an SB3 PPO or SAC), as JSON."""
    algo = type(model).__name__.lower()
    if algo not in _policy_classes():
        raise ValueError(f"only PPO and SAC policies can be described, got {type(model).__name__}")
    kwargs = dict(model.policy_kwargs)
    if algo == "ppo":  # the on-policy algorithms pass use_sde beside policy_kwargs
        kwargs["use_sde"] = bool(model.use_sde)
    kwargs["net_arch"] = model.policy.net_arch
    kwargs["activation_fn"] = model.policy.activation_fn
    for key in _CLASS_KEYS:
        if key in kwargs:
            kwargs[key] = kwargs[key].__name__
    return {"algo": algo, "observation_space": box_to_json(model.observation_space),
            "action_space": box_to_json(model.action_space), "kwargs": kwargs}


def build_policy(spec: Any):
    """An SB3 policy (CPU, eval mode) of the architecture `spec` describes; untrained weights.

    Raises ValueError for an unknown algo, malformed spaces, or kwargs the policy refuses.
    """
    if not isinstance(spec, dict):
        raise ValueError(f"policy spec must be a mapping, got {type(spec).__name__}")
    classes = _policy_classes()
    algo = spec.get("algo")
    if algo not in classes:
        raise ValueError(f"policy spec algo must be one of {sorted(classes)}, got {algo!r}")
    kwargs = spec.get("kwargs", {})
    if not isinstance(kwargs, dict):
        raise ValueError("policy spec kwargs must be a mapping")
    kwargs = {k: (_allowed_class(k, v) if k in _CLASS_KEYS else v) for k, v in kwargs.items()}
    obs = box_from_json(spec.get("observation_space"), "observation_space")
    act = box_from_json(spec.get("action_space"), "action_space")
    try:
        policy = classes[algo](obs, act, lambda _: 0.0, **kwargs)
    except (TypeError, ValueError, KeyError, RuntimeError) as e:
        raise ValueError(f"policy spec kwargs {spec.get('kwargs')!r} do not build a {algo} "
                         f"policy: {e}") from None
    policy.set_training_mode(False)
    return policy


def zip_members(path: Path) -> dict[str, int]:
    """{member name: uncompressed size [bytes]} of a zip; ValueError if it is not a valid zip."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"model file {str(path)!r} does not exist or is not a regular file")
    try:
        with zipfile.ZipFile(path) as zf:
            return {i.filename: i.file_size for i in zf.infolist()}
    except (zipfile.BadZipFile, OSError, EOFError) as e:
        raise ValueError(f"model file {str(path)!r} is not a readable zip archive ({e})") from None


def read_tensors(path: Path, names: list[str] | None = None) -> dict[str, Any]:
    """{name: object} for the `<name>.pth` members of an SB3 zip (all, or `names`), each read
    with `torch.load(weights_only=True)`; ValueError for a corrupt, truncated or hostile file."""
    path = Path(path)
    members = zip_members(path)
    present = [m[:-4] for m in members if m.endswith(".pth")]
    wanted = present if names is None else names
    missing = [n for n in wanted if f"{n}.pth" not in members]
    if missing:
        raise ValueError(f"model file {str(path)!r} has no {', '.join(f'{n}.pth' for n in missing)}:"
                         f" not a complete SB3 model (truncated?); members: {sorted(members)[:8]}")
    out: dict[str, Any] = {}
    with zipfile.ZipFile(path) as zf:
        for name in wanted:
            size = members[f"{name}.pth"]
            if size > MAX_MEMBER_BYTES:
                raise ValueError(f"{name}.pth in {str(path)!r} is {size} bytes, over the "
                                 f"{MAX_MEMBER_BYTES}-byte limit")
            try:
                raw = zf.read(f"{name}.pth")
                out[name] = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
            except Exception as e:  # noqa: BLE001 -- torch raises many types for a bad file
                raise ValueError(f"{name}.pth in {str(path)!r} is not a plain tensor file "
                                 f"(refused by torch.load(weights_only=True): "
                                 f"{type(e).__name__}: {str(e)[:200]})") from None
    return out


def load_policy_weights(path: Path, spec: Any):
    """The policy `spec` describes with the weights of `path`'s policy.pth (no unpickling)."""
    policy = build_policy(spec)
    state = read_tensors(path, ["policy"])["policy"]
    try:
        policy.load_state_dict(state, strict=True)
    except (RuntimeError, TypeError, AttributeError, KeyError) as e:
        raise ValueError(f"policy.pth in {str(path)!r} does not match the architecture its "
                         f"config.json records: {str(e)[:300]}") from None
    return policy
