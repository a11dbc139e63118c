"""The `curve-env` command line: curves, run (zero and reference policy), files, bad arguments."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from baselines.presets import paper_env_config
from curve_env.cli import build_parser, env_config, format_table, main
from curve_env.curves import available

ROOT = Path(__file__).resolve().parents[1]
KEYS = {
    "curve_distance_mean", "curve_distance_max", "spacing_min_ratio", "speed_mean", "speed_cv",
    "speed_error", "contacts", "min_separation", "admitted", "refused", "messages_total",
    "messages_per_admission_max", "return_mean",
}


def _cli(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "SDL_VIDEODRIVER": "dummy"}
    return subprocess.run([sys.executable, "-m", "curve_env", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300, check=False)


def test_curves_lists_every_builtin():
    out = _cli("curves")
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert lines[0].split()[:2] == ["name", "kind"]
    assert [ln.split()[0] for ln in lines[1:]] == available()
    circle = next(ln.split() for ln in lines if ln.startswith("circle "))
    assert circle[1:] == ["parametric", "3.142", "0.242", "13"]


def test_run_reference_policy_writes_json(tmp_path):
    out = _cli("run", "--seconds", "5", "--json", str(tmp_path / "out.json"), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    metrics = json.loads((tmp_path / "out.json").read_text(), parse_constant=_no_constant)
    assert KEYS <= set(metrics)
    assert metrics["steps"] == 100 and metrics["robots"] == 6
    assert set(metrics["admitted"]) == {"circle"}
    assert metrics["admitted"]["circle"] + metrics["refused"] == 6
    assert "curve_distance_mean" in out.stdout and "Traceback" not in out.stderr


def _no_constant(name: str):
    raise AssertionError(f"{name} in the metrics JSON")


def test_run_zero_policy_writes_json_and_png(tmp_path, capsys):
    js, png = tmp_path / "m.json", tmp_path / "run.png"
    rc = main(["run", "--policy", "zero", "--curve", "circle", "--curve", "ellipse",
               "--robots", "4", "--seconds", "2", "--quiet", "--json", str(js), "--plot", str(png),
               "--schedule", '[{"t": 1.0, "add": 1}]'])
    assert rc == 0
    metrics = json.loads(js.read_text())
    assert KEYS <= set(metrics)
    assert metrics["admitted"] == {"circle": 0, "ellipse": 0} and metrics["robots"] == 5
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    table = capsys.readouterr().out
    assert "min_separation" in table and "admitted[ellipse]" in table


def test_schedule_from_a_file(tmp_path, capsys):
    sched = tmp_path / "schedule.json"
    sched.write_text('[{"t": 0.5, "add": 2}]')
    assert main(["run", "--policy", "zero", "--robots", "2", "--seconds", "1", "--quiet",
                 "--schedule", str(sched)]) == 0
    assert " 4  robots" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [
    ["run", "--robots", "-1"], ["run", "--robots", "0"], ["run", "--robots", "10001"],
    ["run", "--robots", "9" * 400], ["run", "--seconds", "0"], ["run", "--seconds", "nan"],
    ["run", "--seconds", "inf"], ["run", "--seed", "-1"], ["run", "--seed", str(2**64)],
    ["run", "--seed", "1.5"], ["run", "--settle", "-1"], ["run", "--preset", "fast"],
    ["run", "--actuation", "legs"], ["run", "--bogus"], ["run", "--set", "comm_radius"],
    ["run", "--set", "=1"], [],
])
def test_bad_arguments_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "error:" in capsys.readouterr().err


@pytest.fixture
def no_stepping(monkeypatch):
    """Any env step fails the test: the error must come before the run."""
    from curve_env.env import CurveTrackingEnv

    def step(self, actions):
        raise AssertionError("the env was stepped before the bad input was reported")

    monkeypatch.setattr(CurveTrackingEnv, "step", step)


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def _fifo(path: Path) -> Path:
    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs on this platform")
    os.mkfifo(path)
    return path


@pytest.mark.parametrize("argv, message", [
    (["--curve", "no_such_curve"], "neither a built-in curve"),
    (["--robots", "500"], "do not fit"),
    (["--seconds", "1e308"], "control steps"),
    (["--seconds", "5001"], "more than the 100000 control steps"),
    (["--seconds", "2", "--settle", "3"], "--settle 3 s is longer"),
    (["--plot", "out.jpg"], "--plot must end in .png"),
    (["--video", "out.avi"], "--video must end in one of"),
    (["--render", "--video", "out.mp4"], "cannot be combined"),
    (["--schedule", "[{"], "neither a JSON list"),
    (["--schedule", '{"t": 1}'], "must be a JSON list"),
    (["--schedule", '[{"t": 1, "add": -1}]'], "schedule[0].add"),
    (["--schedule", "[" * 100_000], "nested too deeply"),
    (["--set", "no_such_key=1"], "unknown env config key 'no_such_key'"),
    (["--set", "robot.max_speed=0.2"], "unknown key 'robot.max_speed'"),
    (["--set", "comm_radius.x=1"], "'comm_radius' has no fields"),
    (["--set", "robot=5"], "robot must be a mapping of RobotParams fields"),
    (["--set", "max_cycles=10"], "'max_cycles' is set by --seconds"),
    (["--set", "render_mode=human"], "set by --render or --video"),
    (["--set", "comm_radius=-1"], "comm_radius must be a finite number > 0"),
    (["--set", "comm_radius=NaN"], "comm_radius must be a finite number > 0, got 'NaN'"),
    (["--set", "comm_radius=fast"], "comm_radius must be a finite number > 0, got 'fast'"),
    (["--set", "reward.distance=-2"], "reward.distance must be a finite weight"),
    (["--set", "n_robots=0"], "n_robots must be >= 1 for a run"),
    (["--set", "n_robots=" + "9" * 400], "n_robots must be an integer"),
    (["--set", "arena=5"], "arena must be a list or tuple"),
    (["--set", "curves=5"], "expected a Curve, built-in name, spec dict or path, got int"),
    (["--set", "curves=[]"], "curves must name at least one curve"),
    (["--set", "control_dt=1e-300"], "control steps"),
])
def test_invalid_settings_print_one_error_line(argv, message, capsys, no_stepping):
    assert main(["run", "--policy", "zero", "--seconds", "1", "--quiet", *argv]) == 2
    assert message in _error_line(capsys)


def test_bad_output_paths_are_refused_before_the_run(tmp_path, capsys, no_stepping):
    run = ["run", "--policy", "zero", "--seconds", "1", "--quiet"]
    (tmp_path / "sub").mkdir()
    cases = [
        (["--json", str(tmp_path)], "is a directory"),
        (["--json", str(tmp_path / "missing" / "m.json")], "does not exist"),
        (["--plot", str(tmp_path / "sub")], "must end in .png"),
        (["--plot", str(tmp_path / "sub.png" / "x.png")], "does not exist"),
        (["--json", str(tmp_path / "a.png"), "--plot", str(tmp_path / "a.png")], "same file"),
        (["--json", str(_fifo(tmp_path / "fifo"))], "not a regular file"),
    ]
    for argv, message in cases:
        assert main([*run, *argv]) == 2, argv
        assert message in _error_line(capsys), argv


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0,
                    reason="needs POSIX permissions that apply (not root)")
def test_unwritable_output_is_refused_before_the_run(tmp_path, capsys, no_stepping):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        assert main(["run", "--policy", "zero", "--seconds", "1", "--quiet",
                     "--json", str(locked / "m.json")]) == 2
    finally:
        locked.chmod(0o700)
    assert "is not writable" in _error_line(capsys)


def test_bad_input_files_print_one_error_line(tmp_path, capsys, no_stepping):
    bad_curve = tmp_path / "bad.json"
    bad_curve.write_text("{not json")
    listed = tmp_path / "list.json"
    listed.write_text("[1, 2]")
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("a: [1, 2\n")
    unknown = tmp_path / "unknown.json"
    unknown.write_text('{"comm_radius": 1.0, "radius": 2}')
    big = tmp_path / "big.json"
    big.write_text(" " * 1_000_001 + "{}")
    schedule_fifo = _fifo(tmp_path / "schedule")
    curve_fifo = _fifo(tmp_path / "curve.json")
    cases = [
        (["--curve", str(bad_curve)], "invalid JSON"),
        (["--curve", str(curve_fifo)], "not a regular file"),
        (["--curve", str(tmp_path)], "not a regular file"),
        (["--schedule", str(schedule_fifo)], "not a regular file"),
        (["--config", str(tmp_path / "none.json")], "no such file"),
        (["--config", str(tmp_path)], "expected a .yaml, .yml or .json file"),
        (["--config", str(bad_curve)], "invalid JSON at line 1"),
        (["--config", str(listed)], "expected a mapping of keys, got list"),
        (["--config", str(bad_yaml)], "invalid YAML"),
        (["--config", str(unknown)], "unknown env config key 'radius'"),
        (["--config", str(big)], "larger than 1000000 bytes"),
    ]
    for argv, message in cases:
        assert main(["run", "--policy", "zero", "--seconds", "1", "--quiet", *argv]) == 2, argv
        assert message in _error_line(capsys), argv


def _config_of(argv: list[str]) -> dict:
    return env_config(build_parser().parse_args(["run", *argv]))


def test_config_sources_in_order(tmp_path):
    yaml_file = tmp_path / "env.yaml"
    yaml_file.write_text("comm_radius: 0.9\nn_robots: 3\nreward: {distance: 3.0, speed: 0.1}\n"
                         "robot: {max_accel: 3.0}\n")
    assert _config_of(["--config", str(yaml_file)]) == {
        "comm_radius": 0.9, "n_robots": 3, "reward": {"distance": 3.0, "speed": 0.1},
        "robot": {"max_accel": 3.0}, "actuation": "unicycle"}
    config = _config_of(["--config", str(yaml_file), "--robots", "4", "--set", "comm_radius=1",
                         "--set", "reward.distance=2", "--set", 'curves=["ellipse"]',
                         "--set", "actuation=holonomic", "--set", "robot.radius=0.03"])
    assert config["n_robots"] == 4 and config["comm_radius"] == 1
    assert config["reward"] == {"distance": 2, "speed": 0.1}
    assert config["robot"] == {"max_accel": 3.0, "radius": 0.03}
    assert config["curves"] == ["ellipse"] and config["actuation"] == "holonomic"
    assert _config_of(["--robots", "4", "--set", "n_robots=5"])["n_robots"] == 5
    assert _config_of(["--set", "spacing=big"])["spacing"] == "big"  # the env refuses it


def test_paper_preset_keeps_its_robot_under_set_fields():
    paper = _config_of(["--preset", "paper"])
    config = _config_of(["--preset", "paper", "--set", "robot.max_accel=5"])
    assert config["robot"] == {**paper["robot"], "max_accel": 5}
    assert config["control_dt"] == paper["control_dt"] == paper_env_config()["control_dt"]


def test_comm_radius_from_set_lets_widely_spaced_curves_run(tmp_path, capsys):
    """The case of issue 12: two curves spaced 0.6 m apart need comm_radius > 0.5 m."""
    spec = tmp_path / "two.json"
    spec.write_text(json.dumps({"n_robots": 4, "curves": [
        {"type": "builtin", "name": "circle", "spacing": 0.6},
        {"type": "builtin", "name": "ellipse", "spacing": 0.6}]}))
    run = ["run", "--seconds", "10", "--quiet", "--config", str(spec)]
    assert main(run) == 2
    assert "comm_radius 0.5 m is below the spacing u_d" in _error_line(capsys)
    out = tmp_path / "m.json"
    assert main([*run, "--set", "comm_radius=1.0", "--json", str(out)]) == 0
    metrics = json.loads(out.read_text())
    assert metrics["robots"] == 4 and set(metrics["admitted"]) == {"circle", "ellipse"}
    assert metrics["spacing"]["circle"] > 0.5 and metrics["admitted"]["circle"] >= 1


def test_bad_flag_in_a_subprocess_has_no_traceback():
    out = _cli("run", "--curve", "no_such_curve", "--policy", "zero")
    assert out.returncode == 2
    assert out.stderr.startswith("error: ") and "Traceback" not in out.stderr


def test_table_is_aligned():
    text = format_table({"speed_mean": 0.0812345, "admitted": {"a": 3, "bb": 4}, "speed_cv": None})
    lines = text.splitlines()
    assert lines[0].split() == ["speed_mean", "0.08123", "m/s"]
    assert lines[1].split() == ["admitted[a]", "3", "robots"]
    assert lines[3].split() == ["speed_cv", "n/a"]
    assert len({ln.index(ln.split()[1]) + len(ln.split()[1]) for ln in lines}) == 1
