"""training.export: the ONNX graph of a trained policy matches `model.predict` on env observations."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")
ort = pytest.importorskip("onnxruntime", reason="the export extra (onnx, onnxruntime) is missing")
pytest.importorskip("onnx", reason="the export extra (onnx, onnxruntime) is missing")

import curve_env
from baselines import ReferencePolicy
from training import export, train
from training.policies import ModelPolicy

torch.set_num_threads(1)


def _train(tmp_path, name: str, algo: str, *extra: str):
    run = tmp_path / name
    hp = (["--hp", "n_steps=64", "--hp", "batch_size=64", "--hp", "n_epochs=1"] if algo == "ppo"
          else ["--hp", "learning_starts=60", "--hp", "batch_size=32"])
    bar = [] if algo == "sac" else ["--no-progress-bar"]  # SAC runs the default progress bar
    train.main(["--algo", algo, "--total-timesteps", "384", "--seed", "0", "--run-dir", str(run),
                "--robots", "3", "--max-cycles", "60", "--checkpoint-minutes", "0", *bar, *hp,
                *extra])
    return run


@pytest.mark.parametrize("name,algo,extra", [
    ("ppo_motion", "ppo", ()),
    ("ppo_full", "ppo", ("--learn-comms", "--obs-mode", "full")),
    ("sac_motion", "sac", ()),
])
def test_onnx_matches_predict_on_env_observations(tmp_path, name, algo, extra):
    run = _train(tmp_path, name, algo, *extra)
    # a briefly trained policy's actions are ~0.01-0.1: make them O(1) and clipped (SAC's
    # squashed), so that a wrong transform shows
    from stable_baselines3 import PPO, SAC

    model = (PPO if algo == "ppo" else SAC).load(run / "model.zip", device="cpu")
    with torch.no_grad():
        (model.policy.action_net if algo == "ppo" else model.actor.mu).weight.mul_(100.0)
    model.save(run / "model.zip")
    onnx_path, json_path = export.main(["--policy", str(run / "model.zip"),
                                        "--onnx", str(tmp_path / "out" / "policy.onnx")])
    doc = json.loads(json_path.read_text())
    config = json.loads((run / "config.json").read_text())
    assert config["observation"] == doc["transform"]  # config.json records the transform
    pol = ModelPolicy(run / "model.zip")
    env = curve_env.parallel_env(**config["env"])
    obs, _ = env.reset(seed=7)
    pol.reset(env)
    ref = ReferencePolicy(env)
    ref.reset()
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    assert [i.name for i in sess.get_inputs()] == [doc["input"]["name"]]
    out_dim = doc["action_mapping"]["policy_output_dim"]
    assert out_dim == (9 if "full" in name else 2)
    steps, spread = 0, 0.0
    while env.agents:
        x = np.stack(list(obs.values()))
        onnx_action = sess.run(None, {"obs": x})[0]
        assert onnx_action.shape == (len(x), 9) and onnx_action.dtype == np.float32
        expected, _ = pol.model.predict(pol._transform(x), deterministic=True)
        np.testing.assert_allclose(onnx_action[:, :out_dim], expected, atol=1e-5, rtol=0)
        spread = max(spread, float(np.abs(expected).max()))
        if out_dim == 2:  # the documented constant comms columns
            silent = env.encode_action((0.0, 0.0))[2:]
            np.testing.assert_array_equal(onnx_action[:, 2:], np.tile(silent, (len(x), 1)))
            assert doc["action_mapping"]["constant_values"] == pytest.approx(silent.tolist())
        obs, *_ = env.step(ref(obs))  # reference-driven states: admitted robots near the curve
        steps += 1
    assert steps == config["env"]["max_cycles"]
    assert spread > 0.1  # the comparison was not between near-zero actions


def test_export_refuses_residual_models_and_bad_paths(tmp_path):
    run = _train(tmp_path, "ppo", "ppo")
    resid = tmp_path / "residual"
    resid.mkdir()
    shutil.copy(run / "model.zip", resid / "model.zip")
    config = json.loads((run / "config.json").read_text())
    config["adapter"]["residual"] = True
    (resid / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match="residual"):
        export.export(resid / "model.zip", tmp_path / "r.onnx")
    with pytest.raises(ValueError, match="onnx"):
        export.export(run / "model.zip", tmp_path / "r.txt")
    with pytest.raises(ValueError, match="policy"):
        export.export(tmp_path / "missing.zip", tmp_path / "r.onnx")
