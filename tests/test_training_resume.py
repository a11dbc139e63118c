"""Training survives being killed: `training.train --resume` continues from the latest
checkpoint, and SIGINT / SIGTERM write one before exiting (training.train, training.checkpoint)."""

from __future__ import annotations

import csv
import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")

from training import checkpoint, train
from training.cli import parse_given
from training.model_files import read_tensors

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]
ROLLOUT = 128 * 3  # n_steps x robot slots
FAST = ["--robots", "3", "--max-cycles", "100", "--no-progress-bar", "--hp", "n_steps=128",
        "--hp", "batch_size=128", "--hp", "n_epochs=1", "--torch-threads", "1"]
HANG_GUARD = 120.0
"""[s] a subprocess that shows no progress for this long has hung (not a timing assertion)"""


def _start(run: Path, *argv: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "SDL_VIDEODRIVER": "dummy"}
    return subprocess.Popen([sys.executable, "-m", "training.train", "--run-dir", str(run), *argv],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _wait_for(proc: subprocess.Popen, ready) -> None:
    deadline = time.monotonic() + HANG_GUARD
    while not ready():
        if proc.poll() is not None:
            _, err = proc.communicate()
            pytest.fail(f"training ended early (status {proc.returncode}): {err.decode()[-2000:]}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail("training made no progress")
        time.sleep(0.05)


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _digests(run: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in (run / "checkpoints").glob("model_*") if p.is_file()}


def _scalar_steps(run: Path, tag: str) -> list[int]:
    """Steps of a TensorBoard scalar as TensorBoard shows them (purged events dropped)."""
    from tensorboard.backend.event_processing.event_multiplexer import EventMultiplexer

    mux = EventMultiplexer().AddRunsFromDirectory(str(run))
    mux.Reload()
    return [e.step for e in mux.Scalars(".", tag)]


def test_sigkill_then_resume_loses_nothing_before_the_checkpoint(tmp_path, capsys):
    run = tmp_path / "run"
    total = 20 * ROLLOUT
    proc = _start(run, "--total-timesteps", str(total), "--checkpoint-steps", str(2 * ROLLOUT), *FAST)
    _wait_for(proc, lambda: len(list((run / "checkpoints").glob("model_*.state.json"))) >= 1)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    assert proc.returncode == -signal.SIGKILL

    _, state = checkpoint.latest(run)
    steps = state["num_timesteps"]
    assert 0 < steps < total and steps % ROLLOUT == 0
    before_rows = [r for r in _rows(run / "progress.csv") if int(r["time/total_timesteps"]) <= steps]
    assert before_rows and int(before_rows[-1]["time/total_timesteps"]) == steps
    before_files = _digests(run)
    saved = read_tensors(run / "checkpoints" / f"model_{steps}.zip")
    twin = tmp_path / "twin"
    shutil.copytree(run, twin)

    resumed = train.prepare(parse_given(train.Args, ["--resume", str(run), "--no-progress-bar"]))
    model = resumed.model
    assert model.num_timesteps == steps and resumed.remaining == total - steps
    for k, v in model.policy.state_dict().items():  # the first resumed iteration's weights
        assert torch.equal(v, saved["policy"][k]), k
    opt = model.policy.optimizer.state_dict()
    for p, s in opt["state"].items():
        for k in ("exp_avg", "exp_avg_sq", "step"):
            assert torch.equal(s[k], saved["policy.optimizer"]["state"][p][k])
    assert np.array_equal(np.random.get_state()[1], np.asarray(state["rng"]["numpy"][1], dtype=np.uint32))
    train.execute(resumed)

    _, final = checkpoint.latest(run)
    assert final["num_timesteps"] == total
    for argv, expected in ((["--resume", str(run)], "complete"),
                           (["--resume", str(run), "--seed", "3"], "takes only")):
        with pytest.raises(SystemExit) as exc:
            train.main(argv)
        assert exc.value.code == 2 and expected in capsys.readouterr().err
    rows = _rows(run / "progress.csv")
    ts = [int(r["time/total_timesteps"]) for r in rows]
    assert ts == list(range(ROLLOUT, total + 1, ROLLOUT))  # every rollout once, none twice
    for old, new in zip(before_rows, rows):
        assert {k: new[k] for k in old} == old
    after_files = _digests(run)
    for name, digest in before_files.items():
        if int(name.split("_")[1].split(".")[0]) <= steps:
            assert after_files[name] == digest, name
    assert len(list(run.glob("events.out.tfevents.*"))) == 2
    tb = _scalar_steps(run, "time/fps")
    assert tb == ts  # the killed segment's events after the checkpoint are purged

    # the same checkpoint resumed again trains to the same weights
    train.execute(train.prepare(parse_given(train.Args, ["--resume", str(twin), "--no-progress-bar"])))
    a = read_tensors(run / "checkpoints" / f"model_{total}.zip", ["policy"])["policy"]
    b = read_tensors(twin / "checkpoints" / f"model_{total}.zip", ["policy"])["policy"]
    assert all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_writes_a_checkpoint_at_the_current_timestep(tmp_path, signum):
    run = tmp_path / "run"
    proc = _start(run, "--total-timesteps", str(10**6), "--checkpoint-minutes", "0", *FAST)
    progress = run / "progress.csv"
    _wait_for(proc, lambda: progress.is_file() and len(progress.read_text().splitlines()) >= 3)
    proc.send_signal(signum)
    try:
        _, err = proc.communicate(timeout=HANG_GUARD)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("training did not stop after the signal")
    assert proc.returncode == 128 + signum, err.decode()[-2000:]
    assert signal.Signals(signum).name in err.decode()
    _, state = checkpoint.latest(run)
    last = int(_rows(progress)[-1]["time/total_timesteps"])
    assert state["num_timesteps"] == last  # the start of the rollout the signal interrupted
    assert (run / "model.zip").read_bytes() == (run / "checkpoints" / f"model_{last}.zip").read_bytes()


def test_sac_resume_restores_the_replay_buffer(tmp_path):
    run = tmp_path / "sac"
    total = 1500
    proc = _start(run, "--algo", "sac", "--total-timesteps", str(total), "--robots", "3",
                  "--max-cycles", "100", "--hp", "learning_starts=60", "--hp", "batch_size=32",
                  "--hp", "buffer_size=3000", "--checkpoint-minutes", "0", "--no-progress-bar")
    _wait_for(proc, lambda: (run / "progress.csv").is_file()
              and len((run / "progress.csv").read_text().splitlines()) >= 2)
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=HANG_GUARD)
    assert proc.returncode == 128 + signal.SIGTERM
    _, state = checkpoint.latest(run)
    steps = state["num_timesteps"]
    resumed = train.prepare(parse_given(train.Args, ["--resume", str(run), "--no-progress-bar"]))
    buf = resumed.model.replay_buffer
    with np.load(run / "checkpoints" / f"model_{steps}.replay.npz") as z:
        assert buf.pos == int(z["pos"]) and buf.pos * 3 == steps  # one row per step of 3 slots
        np.testing.assert_array_equal(buf.observations[:buf.pos], z["observations"])
        np.testing.assert_array_equal(buf.actions[:buf.pos], z["actions"])
    saved = read_tensors(run / "checkpoints" / f"model_{steps}.zip")
    twin = tmp_path / "twin"
    shutil.copytree(run, twin)
    assert torch.equal(resumed.model.log_ent_coef, saved["pytorch_variables"]["log_ent_coef"])
    for k, v in resumed.model.policy.state_dict().items():
        assert torch.equal(v, saved["policy"][k]), k
    assert 0 < steps < total
    train.execute(resumed)
    _, final = checkpoint.latest(run)
    assert final["num_timesteps"] == total == resumed.model.num_timesteps
    assert resumed.model.replay_buffer.pos * 3 == total  # nothing before the checkpoint lost
