"""The `curve-env` command line: curves, run (zero and reference policy), files, bad arguments."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from curve_env.cli import format_table, main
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
    ["run", "--robots", "-1"], ["run", "--seconds", "0"], ["run", "--seconds", "nan"],
    ["run", "--preset", "fast"], ["run", "--actuation", "legs"], ["run", "--bogus"],
    ["run", "--plot", "out.jpg"], ["run", "--video", "out.avi"],
    ["run", "--render", "--video", "out.mp4"], ["run", "--seconds", "2", "--settle", "3"], [],
])
def test_bad_arguments_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "error:" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["--curve", "no_such_curve"], "neither a built-in curve"),
    (["--robots", "500"], "do not fit"),
    (["--schedule", "[{"], "neither a JSON list"),
    (["--schedule", '{"t": 1}'], "must be a JSON list"),
    (["--schedule", '[{"t": 1, "add": -1}]'], "schedule[0].add"),
])
def test_invalid_settings_print_one_error_line(argv, message, capsys):
    assert main(["run", "--policy", "zero", "--seconds", "1", "--quiet", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and message in err[0]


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
