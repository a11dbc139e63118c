"""Bad input to `training.evaluate` / `training.train` ends in `error: ...` with exit status 2,
and model files load without unpickling unless trusted (training.policies, training.model_files)."""

from __future__ import annotations

import base64
import io
import json
import pathlib
import pickle
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")
from stable_baselines3 import PPO

from training import evaluate, train
from training.model_files import policy_spec
from training.policies import ModelPolicy, load_policy
from training.vec_env import CurveVecEnv

torch.set_num_threads(1)
RESULTS = Path(__file__).resolve().parents[1] / "training" / "results"
ENV = {"curves": "circle", "n_robots": 3, "max_cycles": 50}


class Touch:
    """Unpickling this creates `path`: a stand-in for arbitrary code in a pickle."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self):
        return pathlib.Path.touch, (pathlib.Path(self.path),)


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    """A run directory as training.train leaves it: model.zip and config.json (with `policy`)."""
    d = tmp_path_factory.mktemp("run")
    venv = CurveVecEnv(ENV, seed=0)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=48, seed=0, device="cpu",
                policy_kwargs={"net_arch": [32, 16]})
    model.save(d / "model.zip")
    (d / "config.json").write_text(json.dumps({"algo": "ppo", "env": ENV, "adapter": {},
                                               "policy": policy_spec(model)}))
    venv.close()
    return d


def _copy_run(run: Path, dest: Path, zip_bytes: bytes | None = None, config: str | None = None) -> Path:
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "model.zip").write_bytes((run / "model.zip").read_bytes() if zip_bytes is None else zip_bytes)
    if config is not None:
        (dest / "config.json").write_text(config)
    elif (run / "config.json").is_file():
        (dest / "config.json").write_text((run / "config.json").read_text())
    return dest / "model.zip"


def _rezip(src: Path, replace: dict[str, bytes | None]) -> bytes:
    """The zip `src` with members replaced (None: removed)."""
    out = io.BytesIO()
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(out, "w") as zout:
        for name in zin.namelist():
            if name in replace:
                if replace[name] is not None:
                    zout.writestr(name, replace[name])
            else:
                zout.writestr(name, zin.read(name))
    return out.getvalue()


def _exit_error(capsys, main, argv: list[str]) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2, err
    assert "error:" in err and "Traceback" not in err
    return err


def _observations(shape: tuple[int, ...]) -> np.ndarray:
    return np.random.default_rng(0).uniform(-2.0, 2.0, (64,) + shape).astype(np.float32)


# ------------------------------------------------------------------- training.evaluate
EVAL_FAST = ["--episodes", "1", "--seconds", "1", "--settle", "0.5"]


@pytest.mark.parametrize("name,make,expected", [
    # half a zip: zipfile may find the central directory of policy.pth's own inner zip
    ("truncated", lambda z: z[: len(z) // 2], "not a readable zip|not a complete SB3 model"),
    ("truncated_tail", lambda z: z[:-100], "not a readable zip|not a complete SB3 model"),
    ("not_a_zip", lambda z: b"just text\n", "not a readable zip"),
    ("no_policy_pth", "drop", "has no policy.pth"),
    ("corrupt_policy_pth", "corrupt", "policy.pth"),
])
def test_evaluate_refuses_broken_model_files(run, tmp_path, capsys, name, make, expected):
    src = run / "model.zip"
    if make == "drop":
        data = _rezip(src, {"policy.pth": None})
    elif make == "corrupt":
        raw = zipfile.ZipFile(src).read("policy.pth")
        data = _rezip(src, {"policy.pth": raw[: len(raw) // 3]})
    else:
        data = make(src.read_bytes())
    model = _copy_run(run, tmp_path / name, zip_bytes=data)
    for trust in ([], ["--trust-model"]):
        err = _exit_error(capsys, evaluate.main, ["--policy", str(model), *EVAL_FAST, *trust])
        assert str(model) in err
        if not trust:
            assert re.search(expected, err), err


@pytest.mark.parametrize("config,expected", [
    ('{"algo": "ppo", "adapter": {"bogus": 1}}', "adapter"),
    ("{not json", "not valid JSON"),
    ("[1, 2]", "JSON object"),
    ('{"algo": "dqn", "adapter": {}, "env_resolved": {"observation_dim": 59, "action_dim": 2}}',
     "algo"),
    ('{"algo": "ppo", "adapter": {}}', "trust-model"),
])
def test_evaluate_refuses_bad_config_beside_the_model(run, tmp_path, capsys, config, expected):
    model = _copy_run(run, tmp_path / "bad", config=config)
    err = _exit_error(capsys, evaluate.main, ["--policy", str(model), *EVAL_FAST])
    assert expected in err


def test_evaluate_refuses_a_foreign_zip_unless_trusted(run, tmp_path, capsys):
    model = tmp_path / "foreign" / "model.zip"
    model.parent.mkdir()
    model.write_bytes((run / "model.zip").read_bytes())  # an SB3 zip without config.json
    err = _exit_error(capsys, evaluate.main, ["--policy", str(model), *EVAL_FAST])
    assert "--trust-model" in err
    doc = evaluate.main(["--policy", str(model), "--trust-model", "--robots", "3", *EVAL_FAST])
    assert list(doc) == ["foreign"]


@pytest.mark.parametrize("argv,expected", [
    (["--robots", "0"], "--robots"),
    (["--seconds", "1e308"], "--seconds"),
    (["--seconds", "nan"], "--seconds"),
    (["--seed", "-1"], "--seed"),
    (["--episodes", "0"], "--episodes"),
    (["--settle", "1"], "--settle"),
    (["--comms", "loud"], "--comms"),
    (["--curve", "no_such_curve"], "--curve"),
    (["--policy", "greedy"], "greedy"),
    (["--policy", "/nonexistent/model.zip"], "does not exist"),
    (["--actuation", "teleport"], "actuation"),
    (["--config", "/nonexistent.yaml"], "--config"),
    (["--run-dir", "/nonexistent_run"], "--run-dir"),
    (["--robots", "x"], "--robots"),  # argparse's own check, same form
])
def test_evaluate_validates_arguments_before_the_run(capsys, argv, expected):
    err = _exit_error(capsys, evaluate.main, ["--policy", "zero", *EVAL_FAST, *argv])
    assert expected in err


def test_evaluate_validates_output_paths_before_the_run(run, tmp_path, capsys):
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    model = str(run / "model.zip")
    cases = [(["--json", str(tmp_path)], "--json"),  # a directory
             (["--json", str(a_file / "x.json")], "not a directory"),
             (["--json", model, "--policy", model], "input"),
             (["--plot", str(a_file)], "--plot"),
             (["--video", str(a_file)], "--video"),
             (["--json", str(tmp_path / "p" / "metrics.png"), "--plot", str(tmp_path / "p")], "--plot")]
    for argv, expected in cases:
        err = _exit_error(capsys, evaluate.main, ["--policy", "zero", *EVAL_FAST, *argv])
        assert expected in err
    assert not (tmp_path / "p").exists()  # nothing written before the checks pass


def test_evaluate_config_file_errors(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    for text, expected in (("env: [unclosed", "YAML"), ("- a list", "mapping"),
                           ("env: {n_robots: 3, bogus_key: 1}", "bogus_key")):
        bad.write_text(text)
        err = _exit_error(capsys, evaluate.main, ["--policy", "zero", "--config", str(bad), *EVAL_FAST])
        assert expected in err


# ---------------------------------------------------------------------- training.train
def test_train_validates_arguments_before_the_run(tmp_path, capsys):
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "config.json").write_text("{}")
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("train: [1, 2")
    unknown_train = tmp_path / "unknown.yaml"
    unknown_train.write_text("train: {total_timestep: 5}")
    int_curves = tmp_path / "int_curves.yaml"
    int_curves.write_text("env: {curves: 5}")
    list_scenario = tmp_path / "list_scenario.yaml"
    list_scenario.write_text("scenario: [1]")
    out = tmp_path / "out"
    cases = [
        (["--total-timesteps", "0"], "--total-timesteps"),
        (["--seed", "-1"], "--seed"),
        (["--seed", str(2**40)], "--seed"),
        (["--n-envs", "0"], "--n-envs"),
        (["--algo", "dqn"], "--algo"),
        (["--hp", "bogus=1"], "bogus"),
        (["--hp", "n_steps"], "NAME=VALUE"),
        (["--hp", "policy_kwargs=3"], "policy_kwargs"),
        (["--hp", "n_steps=abc"], "--hp n_steps"),
        (["--hp", "n_steps=0"], "--hp n_steps"),
        (["--hp", "gamma=2"], "--hp gamma"),
        (["--hp", "learning_rate=-1"], "--hp learning_rate"),
        (["--hp", "clip_range=[1, 2]"], "hyperparameters"),
        (["--reward", "distance=heavy"], "--reward"),
        (["--schedule", "{not json"], "--schedule"),
        (["--robots", "0"], "robot"),
        (["--curves", "no_such_curve"], "no_such_curve"),
        (["--eval-every", "10", "--eval-seconds", "2", "--eval-settle", "3"], "--eval-settle"),
        (["--eval-seconds", "inf"], "--eval-seconds"),
        (["--checkpoint-minutes", "-1"], "--checkpoint-minutes"),
        (["--torch-threads", "0"], "--torch-threads"),
        (["--batched", "-1"], "--batched"),
        (["--config", str(tmp_path / "missing.yaml")], "--config"),
        (["--config", str(bad_yaml)], "YAML"),
        (["--config", str(unknown_train)], "total_timestep"),
        (["--config", str(int_curves)], "curves"),
        (["--config", str(list_scenario)], "scenario"),
        (["--run-dir", str(a_file)], "--run-dir"),
        (["--run-dir", str(taken)], "already holds a run"),
        (["--resume", str(tmp_path)], "--resume"),
    ]
    for argv, expected in cases:
        extra = [] if "--run-dir" in argv or "--resume" in argv else ["--run-dir", str(out)]
        err = _exit_error(capsys, train.main, ["--total-timesteps", "64", *extra, *argv])
        assert expected in err, (argv, err)
        assert not out.exists(), argv  # nothing written before the checks pass


def test_train_refuses_a_buffer_larger_than_the_ram_share(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(train, "MAX_BUFFER_FRACTION", 1e-9)  # any buffer is too large
    for algo, name in (("ppo", "n_steps"), ("sac", "buffer_size")):
        err = _exit_error(capsys, train.main, ["--algo", algo, "--robots", "2",
                                              "--run-dir", str(tmp_path / algo)])
        assert f"--hp {name}" in err and "GiB" in err
        assert not (tmp_path / algo).exists()


# ------------------------------------------------------------------------ safe loading
def test_loading_never_unpickles_the_data_entry(run, tmp_path):
    marker = tmp_path / "pwned"
    payload = base64.b64encode(pickle.dumps(Touch(marker))).decode()
    src = run / "model.zip"
    data = json.loads(zipfile.ZipFile(src).read("data"))
    data["policy_class"][":serialized:"] = payload  # SB3's load unpickles this first
    data["payload"] = {":type:": "<class 'object'>", ":serialized:": payload}
    model = _copy_run(run, tmp_path / "crafted", zip_bytes=_rezip(src, {"data": json.dumps(data)}))

    safe = ModelPolicy(model)
    assert not marker.exists()
    reference = PPO.load(src, device="cpu")  # the untouched file
    obs = _observations(reference.observation_space.shape)
    np.testing.assert_array_equal(safe.model.predict(obs, deterministic=True)[0],
                                  reference.predict(obs, deterministic=True)[0])
    assert not marker.exists()
    with pytest.raises(ValueError, match="SB3 could not load"):  # the payload ran: no policy_class
        ModelPolicy(model, trust=True)
    assert marker.exists()


def test_a_pickle_payload_in_policy_pth_is_refused(run, tmp_path):
    marker = tmp_path / "pwned"
    model = _copy_run(run, tmp_path / "crafted",
                      zip_bytes=_rezip(run / "model.zip", {"policy.pth": pickle.dumps(Touch(marker))}))
    with pytest.raises(ValueError, match="weights_only"):
        load_policy(str(model))
    assert not marker.exists()


def test_weights_of_another_architecture_are_refused(run, tmp_path):
    cfg = json.loads((run / "config.json").read_text())
    cfg["policy"]["kwargs"]["net_arch"] = [8]
    model = _copy_run(run, tmp_path / "other", config=json.dumps(cfg))
    with pytest.raises(ValueError, match="does not match the architecture"):
        ModelPolicy(model)
    cfg["policy"]["kwargs"]["activation_fn"] = "os.system"
    (tmp_path / "other" / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match="activation_fn"):
        ModelPolicy(model)


def test_foreign_zip_needs_trust_in_the_python_api(run, tmp_path):
    model = tmp_path / "foreign" / "model.zip"
    model.parent.mkdir()
    model.write_bytes((run / "model.zip").read_bytes())
    with pytest.raises(ValueError, match="trust"):
        ModelPolicy(model)
    trusted = ModelPolicy(model, trust=True)
    obs = _observations(trusted.model.observation_space.shape)
    safe = ModelPolicy(run / "model.zip")
    np.testing.assert_array_equal(trusted.model.predict(obs, deterministic=True)[0],
                                  safe.model.predict(obs, deterministic=True)[0])


@pytest.mark.parametrize("run_dir", sorted(p.parent for p in RESULTS.glob("*/model.zip")),
                         ids=lambda p: p.name)
def test_committed_models_load_safely_with_the_actions_of_sb3_load(run_dir):
    safe = ModelPolicy(run_dir / "model.zip")
    if np.lib.NumpyVersion(np.__version__) < "2.0.0":
        pytest.skip("the committed models were pickled under numpy 2: SB3's own load (the "
                    "trusted path this compares with) needs numpy >= 2")
    reference = PPO.load(run_dir / "model.zip", device="cpu")
    # recorded before config.json held the architecture: the observation bounds are not known
    assert safe.model.observation_space.shape == reference.observation_space.shape
    assert safe.model.action_space == reference.action_space
    obs = _observations(reference.observation_space.shape)
    np.testing.assert_array_equal(safe.model.predict(obs, deterministic=True)[0],
                                  reference.predict(obs, deterministic=True)[0])
