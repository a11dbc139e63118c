"""The packaged scenario configs (training/configs/): loadable by name, shipped in the wheel."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from curve_env.config import EnvConfig
from training.configs import available, load_config

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "training" / "configs"


def test_every_packaged_config_loads_by_name():
    names = available()
    assert names == sorted(p.stem for p in SOURCE.glob("*.yaml")) and "circle" in names
    for name in names:
        doc = load_config(name)
        assert doc == load_config(f"{name}.yaml") == load_config(str(SOURCE / f"{name}.yaml"))
        assert doc["scenario"] and isinstance(doc["env"], dict)
        EnvConfig.from_kwargs(**doc["env"])  # each env section is a valid env config


def test_training_scripts_resolve_configs_by_name():
    pytest.importorskip("stable_baselines3", reason="the train extra is not installed")
    from training.train import resolve

    config = resolve({"config": "circle"})
    assert config["scenario"] == "circle" and config["config_file"] == "circle"
    assert config["env"] == load_config("circle")["env"]


def test_a_path_wins_over_a_name_and_unknown_names_are_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "circle.yaml").write_text("scenario: mine\nenv: {n_robots: 2}\n")
    assert load_config("circle.yaml")["scenario"] == "mine"
    assert load_config("circle")["scenario"] == "circle"
    with pytest.raises(ValueError, match=r"--config 'nope' is neither a file nor a packaged "
                                         r"config \(circle, "):
        load_config("nope")
    (tmp_path / "list.yaml").write_text("- 1\n")
    with pytest.raises(ValueError, match="expected a mapping"):
        load_config("list.yaml")


def test_wheel_ships_the_configs_and_they_load_outside_the_checkout(tmp_path):
    """Build the wheel, unpack it away from the source tree, load every config by name there."""
    pytest.importorskip("setuptools", reason="building the wheel needs setuptools")
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", ".venv*", "runs", "build", "*.egg-info", "__pycache__", "tests", "results"))
    built = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
         "-w", str(tmp_path / "dist"), str(src)],
        capture_output=True, text=True, timeout=300, check=False)
    assert built.returncode == 0, built.stderr
    (wheel,) = (tmp_path / "dist").glob("curve_env-*.whl")
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as zf:
        assert {f"training/configs/{n}.yaml" for n in available()} <= set(zf.namelist())
        zf.extractall(site)
    probe = ("import json, training.configs as c; "
             "print(json.dumps({'file': c.__file__, "
             "'scenarios': {n: c.load_config(n)['scenario'] for n in c.available()}}))")
    env = {**os.environ, "PYTHONPATH": str(site)}
    out = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    found = json.loads(out.stdout)
    assert Path(found["file"]).is_relative_to(site)
    assert found["scenarios"] == {n: load_config(n)["scenario"] for n in available()}
