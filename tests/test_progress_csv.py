"""progress.csv survives a SIGKILL at any moment (training.checkpoint: CSVLog, truncate_csv,
resumed_logger): the rows up to the checkpoint are kept, every row once, whatever the order in
which each process adds new columns."""

from __future__ import annotations

import csv
import os
import re
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from training import checkpoint

ROOT = Path(__file__).resolve().parents[1]
TS = "time/total_timesteps"

# Writes rows 1..n to progress.csv of argv[1] (resumed at argv[3] if > 0), the keys of row t being
# BASE plus, from row LATE on, LATE_KEYS; SIGKILLs itself at the moment named by argv[4].
WRITER = textwrap.dedent("""
    import os, signal, sys
    from pathlib import Path
    from training import checkpoint
    run, n, resume, kill = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
    BASE = [f"base/k{i}" for i in range(20)]
    LATE = 3
    LATE_KEYS = [f"train/k{i}" for i in range(12)]
    from stable_baselines3.common.logger import Logger
    path = run / "progress.csv"  # resumed_logger's CSV part (without TensorBoard, for speed)
    keys = checkpoint.truncate_csv(path, "time/total_timesteps", resume) if resume else None
    lg = Logger(str(run), [checkpoint.csv_log(path, keys)])
    real_write, real_replace = os.write, os.replace
    def cut_write(fd, data):  # the kill lands in the middle of a row
        real_write(fd, data[:len(data) // 2])
        os.kill(os.getpid(), signal.SIGKILL)
    def cut_replace(src, dst):  # the kill lands in the middle of a new-column rewrite
        os.kill(os.getpid(), signal.SIGKILL)
    for t in range(resume + 1, n + 1):
        if kill == f"row{t}":
            os.write = cut_write
        if kill == f"rewrite{t}":
            os.replace = cut_replace
        for k in BASE + (LATE_KEYS if t >= LATE else []):
            lg.record(k, t + 0.5)
        lg.record("time/total_timesteps", t)
        lg.dump(t)
""")


def _write(run: Path, n: int, resume: int = 0, kill: str = "", hashseed: int = 0) -> int:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONHASHSEED": str(hashseed)}
    return subprocess.run([sys.executable, "-c", WRITER, str(run), str(n), str(resume), kill],
                          check=False, cwd=ROOT, env=env, timeout=120).returncode


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _check(path: Path, n: int) -> None:
    rows = _rows(path)
    assert [int(r[TS]) for r in rows] == list(range(1, n + 1))  # every row once, in order
    for r in rows:
        t = int(r[TS])
        assert all(v == f"{t + 0.5}" for k, v in r.items() if k.startswith("base/"))
        assert all(v == (f"{t + 0.5}" if t >= 3 else "") for k, v in r.items() if k.startswith("train/"))


@pytest.mark.parametrize("kill", ["row2", "rewrite3", "row3", "row5"])
def test_a_kill_at_a_bad_moment_then_resume_keeps_every_row_once(tmp_path, kill):
    """Killed in the middle of a row or of the rewrite that adds columns (row 3 adds the
    train/ columns), resumed from a checkpoint at the last complete row: nothing lost."""
    run = tmp_path / "run"
    run.mkdir()
    assert _write(run, 8, kill=kill, hashseed=1) == -signal.SIGKILL
    done = int(re.sub(r"\D", "", kill)) - 1  # rows written completely before the kill
    text = (run / "progress.csv").read_text()
    if kill.startswith("row"):
        assert not text.endswith("\n")  # the cut-short row is there
    header, rows = checkpoint.read_csv_log(run / "progress.csv")
    assert [int(r[header.index(TS)]) for r in rows] == list(range(1, done + 1))
    assert _write(run, 8, resume=done, hashseed=2) == 0  # another order of new keys
    _check(run / "progress.csv", 8)


def test_resume_after_the_killed_run_went_past_the_checkpoint(tmp_path):
    """Rows after the checkpoint, and a cut-short one, are dropped; those before are kept."""
    run = tmp_path / "run"
    run.mkdir()
    assert _write(run, 8, kill="row7", hashseed=3) == -signal.SIGKILL
    assert _write(run, 8, resume=2, hashseed=4) == 0  # the columns row 3 adds are new again
    _check(run / "progress.csv", 8)
    assert _write(run, 10, resume=8, kill="row10", hashseed=5) == -signal.SIGKILL
    assert _write(run, 12, resume=9, hashseed=6) == 0
    _check(run / "progress.csv", 12)


def test_truncate_csv_drops_rows_without_the_column_and_returns_the_header(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("a,time/total_timesteps,b\n1,10,x\n2,,y\n3,20,z\n4,30\n5,15,w,extra\n6,1")
    assert checkpoint.truncate_csv(path, TS, 20) == ["a", TS, "b"]
    assert path.read_text() == "a,time/total_timesteps,b\n1,10,x\n3,20,z\n"
    assert checkpoint.truncate_csv(tmp_path / "none.csv", TS, 5) == []


def test_a_resumed_event_file_sorts_after_one_made_in_the_same_second(tmp_path):
    """TensorBoard reads event files in name order (the creation second, then host and pid): a
    killed segment's file created in the resume's second, under a pid that sorts later, must
    still be read first, or the purged events would be shown after the resumed ones."""
    import socket
    import time

    killed = tmp_path / f"events.out.tfevents.{int(time.time()):010d}.{socket.gethostname()}.99999999.0"
    killed.write_bytes(b"")
    logger = checkpoint.resumed_logger(tmp_path, 0, stdout=False)
    try:
        names = sorted(p.name for p in tmp_path.glob("events.out.tfevents.*"))
        assert len(names) == 2 and names[0] == killed.name
    finally:
        logger.close()
