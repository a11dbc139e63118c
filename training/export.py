"""Export a trained SB3 policy to ONNX: `python -m training.export --policy RUN/model.zip --onnx OUT.onnx`.

The graph maps the env's raw observation rows to env action rows, so it runs beside the env
with numpy and onnxruntime alone (no torch, no Stable-Baselines3):

```
obs (n, D) float32, obs_mode="raw"
  -> the run's observation transform (`training.vec_env.ObsTransform`): obs[:, index] * scale,
     for obs_mode="motion" with tanh(obs[:, d] / FINE_DISTANCE) appended
  -> the deterministic actor (PPO: the Gaussian's mean, clipped to the action space;
     SAC: tanh of the mean, mapped onto the action space), as `model.predict(deterministic=True)`
  -> action (n, 9) float32
```

A motion-only model (the default, `learn_comms=False`) outputs 2 numbers; the graph puts them in
columns 0, 1 and fills columns 2..8 with the constant "no target, no message"
(`encode_action((0, 0))[2:]`). Its run took those columns from a comms source (`comms` in the
run's adapter options, by default `baselines.ReferencePolicy`): to reproduce its admissions,
overwrite columns 2..8 with that source's actions. Residual models (the policy's output added
to the reference's command) need the reference at run time and are refused.

`OUT.json` beside the graph records the layout of the input row, the transform (indices, field
names, scales), the action mapping, obs_mode and the library versions. The model is loaded as
`training.evaluate` loads it: the network rebuilt from the run's config.json, the weights with
`torch.load(weights_only=True)`, nothing unpickled.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import asdict, dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

import curve_env
from curve_env.spaces import ACTION_DIM, FINE_DISTANCE, MOTION
from training.cli import parse_given
from training.policies import find_run_config, load_model
from training.vec_env import AdapterOptions, ObsTransform

OPSET = 17
"""ONNX opset of the exported graph (onnxruntime >= 1.14 runs it)"""
INPUT, OUTPUT = "obs", "action"


@dataclass
class Args:
    policy: str = ""
    """the SB3 model (.zip) of a training run; its config.json must be beside it or one level up"""
    onnx: str = ""
    """output ONNX file; the JSON description is written beside it (same name, .json)"""


class ExportedActor(torch.nn.Module):
    """Raw env observation rows (n, D) -> env action rows (n, 9), deterministic."""

    def __init__(self, model, transform: ObsTransform, algo: str, tail: NDArray[np.float32]) -> None:
        super().__init__()
        self.policy = getattr(model, "policy", model)  # an SB3 algorithm or its policy
        self.algo = algo
        self.motion = transform.mode == "motion"
        self.register_buffer("index", torch.as_tensor(transform._idx, dtype=torch.int64))
        self.register_buffer("scale", torch.as_tensor(transform._scale, dtype=torch.float32))
        self.fine = transform.layout["curve_distance"].start
        space = model.action_space
        self.register_buffer("low", torch.as_tensor(space.low, dtype=torch.float32))
        self.register_buffer("high", torch.as_tensor(space.high, dtype=torch.float32))
        self.register_buffer("tail", torch.as_tensor(tail, dtype=torch.float32))
        self.has_tail = tail.size > 0

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs[:, self.index] * self.scale
        if self.motion:
            x = torch.cat((x, torch.tanh(obs[:, self.fine:self.fine + 1] / FINE_DISTANCE)), dim=1)
        if self.algo == "ppo":
            features = self.policy.extract_features(x)
            if isinstance(features, tuple):  # separate actor and critic extractors
                features = features[0]
            mean = self.policy.action_net(self.policy.mlp_extractor.forward_actor(features))
            action = torch.maximum(torch.minimum(mean, self.high), self.low)
        else:
            mean, _, _ = self.policy.actor.get_action_dist_params(x)
            action = self.low + 0.5 * (torch.tanh(mean) + 1.0) * (self.high - self.low)
        if self.has_tail:
            action = torch.cat((action, self.tail.expand(obs.shape[0], -1)), dim=1)
        return action


def export(policy: str | Path, onnx_path: str | Path) -> tuple[Path, Path]:
    """Write the ONNX graph of `policy` (an SB3 model .zip of a training run) and its JSON
    description; returns (onnx path, json path)."""
    policy, onnx_path = Path(policy), Path(onnx_path)
    if not policy.is_file():
        raise ValueError(f"policy must be an existing model .zip, got {str(policy)!r}")
    if onnx_path.suffix != ".onnx":
        raise ValueError(f"onnx must be a path ending in .onnx, got {str(onnx_path)!r}")
    config = find_run_config(policy)
    options = AdapterOptions(**config.get("adapter", {}))
    if options.residual:
        raise ValueError("a residual model adds its output to the reference controller's "
                         "command at run time: it cannot be exported on its own")
    algo = config.get("algo", "ppo")
    model = load_model(policy, config)
    env = curve_env.parallel_env(**config.get("env", {}))
    transform = ObsTransform.for_env(env, options.obs_mode)
    if (transform.size,) != tuple(model.observation_space.shape):
        raise ValueError(f"the model expects observations of shape {model.observation_space.shape}"
                         f", its run's env and adapter give {(transform.size,)}")
    out_dim = int(model.action_space.shape[0])
    if out_dim not in (MOTION.stop, ACTION_DIM):
        raise ValueError(f"the model's action has {out_dim} numbers; expected 2 or {ACTION_DIM}")
    tail = env.encode_action((0.0, 0.0))[MOTION.stop:] if out_dim < ACTION_DIM \
        else np.zeros(0, dtype=np.float32)
    module = ExportedActor(model, transform, algo, tail).eval()
    sample, _ = env.reset(seed=0)
    obs = torch.as_tensor(np.stack(list(sample.values())), dtype=torch.float32)
    onnx_path.parent.mkdir(parents=True, exist_ok=True)
    with torch.no_grad(), warnings.catch_warnings():
        # the TorchScript exporter: torch's default (dynamo) one needs onnxscript, and it fails
        # on SB3's full policy (its Normal distribution); this graph is plain tensor algebra
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        torch.onnx.export(module, (obs,), str(onnx_path), input_names=[INPUT],
                          output_names=[OUTPUT], dynamic_axes={INPUT: {0: "n"}, OUTPUT: {0: "n"}},
                          opset_version=OPSET, dynamo=False)
    env.close()
    json_path = onnx_path.with_suffix(".json")
    json_path.write_text(json.dumps(describe(config, options, transform, algo, out_dim, tail,
                                             policy, onnx_path), indent=1))
    return onnx_path, json_path


def describe(config: dict, options: AdapterOptions, transform: ObsTransform, algo: str,
             out_dim: int, tail: NDArray, policy: Path, onnx_path: Path) -> dict[str, Any]:
    """The JSON written beside the graph."""
    lay = transform.layout
    if out_dim == ACTION_DIM:
        mapping = "the policy's output is the env action (motion and communication)"
    else:
        mapping = (f"columns 0, 1: the policy's motion output; columns 2..8: the constant "
                   f"'no target, no message' (encode_action((0, 0))[2:]); the run took them from "
                   f"the comms source {options.comms!r}: overwrite them with its actions to "
                   "reproduce the run's admissions")
    return {
        "onnx": onnx_path.name,
        "source": str(policy),
        "algo": algo,
        "input": {"name": INPUT, "shape": ["n", lay.size], "dtype": "float32",
                  "obs_mode": "raw", "layout": {k: [s.start, s.stop] for k, s in lay.slices.items()}},
        "output": {"name": OUTPUT, "shape": ["n", ACTION_DIM], "dtype": "float32"},
        "transform": transform.describe(),
        "action_mapping": {"policy_output_dim": out_dim, "motion_columns": [0, 1],
                           "constant_columns": list(range(out_dim, ACTION_DIM)),
                           "constant_values": [float(v) for v in tail], "description": mapping},
        "adapter": asdict(options),
        "env_config": config.get("env", {}),
        "opset": OPSET,
        "versions": {name: _version(name) for name in
                     ("curve_env", "torch", "stable_baselines3", "onnx", "onnxruntime", "numpy")},
    }


def _version(name: str) -> str | None:
    try:
        return metadata.version(name.replace("_", "-"))
    except metadata.PackageNotFoundError:
        return None


def main(argv: list[str] | None = None) -> tuple[Path, Path]:
    args = Args(**parse_given(Args, argv, __doc__.split("\n\n")[0]))
    torch.set_num_threads(1)
    paths = export(args.policy, args.onnx)
    print(f"wrote {paths[0]} and {paths[1]}")
    return paths


if __name__ == "__main__":
    main()
