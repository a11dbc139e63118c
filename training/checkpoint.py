"""Resumable checkpoints of an SB3 run, written and read without unpickling.

A checkpoint at `S` timesteps is three files in `RUN_DIR/checkpoints/`:

| file | what | read back with |
|---|---|---|
| `model_S.zip` | SB3's own save: policy, optimiser(s), torch variables (and pickled `data`) | the `*.pth` members only, `torch.load(weights_only=True)`; `data` is never read |
| `model_S.replay.npz` | SAC: the filled part of the replay buffer (latest checkpoint only) | `numpy.load(allow_pickle=False)` |
| `model_S.state.json` | timestep and update counts, episode statistics, RNG states (torch, numpy, Python, action space), logger values not yet written, SHA-256 of the files above | `json` |

`model_S.state.json` is written last, by an atomic rename, so a run killed while saving leaves
the previous checkpoint as the latest complete one. Checkpoints are taken at rollout boundaries
(after a gradient update, before the next rollout starts): a stop requested mid-rollout saves the
state of the rollout's start, and the partial rollout, which no update has used, is collected
again after the resume. What is not restored: the env's episodes in progress (the resumed run
starts fresh episodes, seeded from the run seed and S) and SB3's per-`learn` iteration counter
(`time/iterations` restarts).
"""

from __future__ import annotations

import base64
import csv
import hashlib
import io
import json
import os
import random
import re
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch

STATE_FORMAT = 1
_STATE_RE = re.compile(r"^model_(\d+)\.state\.json$")


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".tmp_{path.name}")
    with tmp.open("wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


# ------------------------------------------------------------------------ RNG states
def capture_rng(model) -> dict[str, Any]:
    """Every RNG state training draws from (torch, numpy's global, Python's, the action space)."""
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(),
            "python": random.getstate(),
            "action_space": model.action_space.np_random.bit_generator.state}


def _rng_to_json(rng: dict[str, Any]) -> dict[str, Any]:
    name, keys, pos, has_gauss, gauss = rng["numpy"]
    return {"torch": base64.b64encode(rng["torch"].numpy().tobytes()).decode(),
            "numpy": [name, keys.tolist(), int(pos), int(has_gauss), float(gauss)],
            "python": [rng["python"][0], list(rng["python"][1]), rng["python"][2]],
            "action_space": rng["action_space"]}


def _restore_rng(model, doc: dict[str, Any]) -> None:
    torch.set_rng_state(torch.frombuffer(bytearray(base64.b64decode(doc["torch"])), dtype=torch.uint8))
    name, keys, pos, has_gauss, gauss = doc["numpy"]
    np.random.set_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, gauss))
    version, internal, gauss_next = doc["python"]
    random.setstate((version, tuple(internal), gauss_next))
    model.action_space.np_random.bit_generator.state = doc["action_space"]


def pending_log(model) -> dict[str, Any]:
    """Logger values recorded but not yet written (PPO's train/* wait for the next dump)."""
    lg = model.logger
    return {k: [v.item() if isinstance(v, np.generic) else v, lg.name_to_excluded.get(k)]
            for k, v in lg.name_to_value.items() if isinstance(v, (int, float, str, np.number))}


# ----------------------------------------------------------------------- save / load
class Boundary:
    """The state at the start of the current rollout: what a checkpoint saves."""

    def __init__(self, model) -> None:
        self.steps = int(model.num_timesteps)
        self.rng = capture_rng(model)
        self.log = pending_log(model)
        self.n_updates = int(getattr(model, "_n_updates", 0))
        self.episode_num = int(getattr(model, "_episode_num", 0))


def save(model, run_dir: Path, at: Boundary) -> Path:
    """Write the checkpoint of `model` at boundary `at`; returns its state.json path.

    `model`'s weights and optimiser must be those of `at` (nothing updated since).
    """
    ckpt = run_dir / "checkpoints"
    ckpt.mkdir(parents=True, exist_ok=True)
    zip_path = ckpt / f"model_{at.steps}.zip"
    tmp_zip = ckpt / f".tmp_model_{at.steps}.zip"
    model.save(tmp_zip)
    os.replace(tmp_zip, zip_path)
    files = {zip_path.name: _sha256(zip_path)}
    buffer = getattr(model, "replay_buffer", None)
    if buffer is not None:
        replay = ckpt / f"model_{at.steps}.replay.npz"
        _write_atomic(replay, _replay_bytes(buffer))
        files[replay.name] = _sha256(replay)
    state = {"format": STATE_FORMAT, "num_timesteps": at.steps, "n_updates": at.n_updates,
             "episode_num": at.episode_num, "files": files, "rng": _rng_to_json(at.rng),
             "log": at.log,
             "ep_info_buffer": _episodes(model.ep_info_buffer),
             "ep_success_buffer": [bool(x) for x in (model.ep_success_buffer or [])]}
    path = ckpt / f"model_{at.steps}.state.json"
    _write_atomic(path, json.dumps(state).encode())
    if buffer is not None:  # only the latest replay buffer is kept (it can be large)
        for old in ckpt.glob("model_*.replay.npz"):
            if old.name != f"model_{at.steps}.replay.npz":
                old.unlink()
    return path


def _episodes(buf) -> list[dict[str, float]]:
    return [{k: float(v) for k, v in ep.items() if isinstance(v, (int, float, np.number))}
            for ep in (buf or [])]


def _replay_bytes(buffer) -> bytes:
    n = buffer.buffer_size if buffer.full else buffer.pos
    arrays = {name: getattr(buffer, name)[:n] for name in
              ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
              if isinstance(getattr(buffer, name, None), np.ndarray)}
    out = io.BytesIO()
    np.savez(out, pos=np.int64(buffer.pos), full=np.bool_(buffer.full), **arrays)
    return out.getvalue()


def _restore_replay(buffer, path: Path) -> None:
    with np.load(path, allow_pickle=False) as z:
        for name in z.files:
            if name in ("pos", "full"):
                continue
            target = getattr(buffer, name)
            if z[name].shape[1:] != target.shape[1:] or len(z[name]) > len(target):
                raise ValueError(f"{str(path)!r}: {name} of shape {z[name].shape} does not fit "
                                 f"the run's replay buffer {target.shape}")
            target[:len(z[name])] = z[name]
        buffer.pos, buffer.full = int(z["pos"]), bool(z["full"])


def read_state(path: Path) -> dict[str, Any]:
    """A checkpoint's state.json, checked against its files; ValueError if incomplete."""
    try:
        state = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ValueError(f"checkpoint state {str(path)!r} is unreadable ({e})") from None
    if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
        raise ValueError(f"checkpoint state {str(path)!r} is not format {STATE_FORMAT}")
    for name, digest in state["files"].items():
        f = path.parent / name
        if not f.is_file() or _sha256(f) != digest:
            raise ValueError(f"checkpoint file {str(f)!r} is missing or changed since it was saved")
    return state


def latest(run_dir: Path) -> tuple[Path, dict[str, Any]]:
    """(state.json path, state) of the newest complete checkpoint of a run; ValueError if none."""
    ckpt = run_dir / "checkpoints"
    found = sorted(((int(m.group(1)), p) for p in ckpt.glob("model_*.state.json")
                    if (m := _STATE_RE.match(p.name))), reverse=True)
    problems = []
    for _, path in found:
        try:
            return path, read_state(path)
        except ValueError as e:
            problems.append(str(e))
    raise ValueError(f"no complete resumable checkpoint in {str(ckpt)!r}"
                     + (f" ({'; '.join(problems)})" if problems else ""))


def restore(model, state_path: Path, state: dict[str, Any]) -> None:
    """Load a checkpoint into a freshly built `model` of the same configuration."""
    from stable_baselines3.common.save_util import recursive_setattr

    from training.model_files import read_tensors

    steps = int(state["num_timesteps"])
    tensors = read_tensors(state_path.parent / f"model_{steps}.zip")
    modules, variables = model._get_torch_save_params()
    try:
        model.set_parameters({k: tensors[k] for k in modules}, exact_match=True, device="cpu")
        for name in variables:
            recursive_setattr(model, f"{name}.data", tensors["pytorch_variables"][name].data)
    except (KeyError, RuntimeError, ValueError) as e:
        raise ValueError(f"checkpoint {str(state_path)!r} does not match the run's model: "
                         f"{str(e)[:300]}") from None
    buffer = getattr(model, "replay_buffer", None)
    if buffer is not None:
        _restore_replay(buffer, state_path.parent / f"model_{steps}.replay.npz")
    model.num_timesteps = steps
    model._n_updates = int(state["n_updates"])
    model._episode_num = int(state["episode_num"])
    model.ep_info_buffer = deque(state["ep_info_buffer"], maxlen=model._stats_window_size)
    model.ep_success_buffer = deque(state["ep_success_buffer"], maxlen=model._stats_window_size)
    _restore_rng(model, state["rng"])


def restore_log(model, state: dict[str, Any]) -> None:
    """Re-record the logger values the checkpoint held back (after the logger is set)."""
    for key, (value, excluded) in state["log"].items():
        model.logger.record(key, value, exclude=tuple(excluded) if excluded else None)


# -------------------------------------------------------------------------- log files
def _complete_lines(path: Path) -> str:
    """The text of `path` up to its last newline: a row a kill cut short is not a row."""
    data = path.read_bytes()
    return data[:data.rfind(b"\n") + 1].decode()


def read_csv_log(path: Path) -> tuple[list[str], list[list[str]]]:
    """(header, rows) of a CSV log: only complete lines, only rows as wide as the header."""
    if not path.is_file():
        return [], []
    rows = list(csv.reader(io.StringIO(_complete_lines(path), newline="")))
    if not rows:
        return [], []
    return rows[0], [r for r in rows[1:] if len(r) == len(rows[0])]


def truncate_csv(path: Path, column: str, last: int) -> list[str]:
    """Drop the rows of a CSV log written after timestep `last` (from a killed segment), and
    any row a kill cut short; returns the header (the columns the log keeps)."""
    header, rows = read_csv_log(path)
    if column not in header:
        return header
    i = header.index(column)

    def kept(r: list[str]) -> bool:
        try:
            return float(r[i]) <= last
        except ValueError:  # empty or not a number: not a row of a checkpointed rollout
            return False

    _write_csv_atomic(path, header, [r for r in rows if kept(r)])
    return header


def _write_csv_atomic(path: Path, header: list[str], rows: list[list[str]]) -> None:
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    _write_atomic(path, out.getvalue().encode())


def _csv_log_class():
    from stable_baselines3.common.logger import (
        Figure,
        FormatUnsupportedError,
        HParam,
        Image,
        KVWriter,
        Video,
        filter_excluded_keys,
    )

    class CSVLog(KVWriter):
        """progress.csv, as SB3's CSVOutputFormat writes it, but safe to kill at any moment.

        SB3 rewrites the file in place (from offset 0, without truncating) whenever a key is
        new, in the order of a set, and appends through a buffered text file. Here a row is one
        `os.write` to an O_APPEND descriptor (a kill leaves at most one cut-short last line,
        which `read_csv_log` ignores), and a new column rewrites the file to a temporary one
        that replaces it atomically (a kill leaves the old file or the new one, whole); new
        columns are added in sorted order. `keys`: the columns of an existing file to append to.
        """

        def __init__(self, path: Path, keys: list[str] | None = None) -> None:
            self.path = Path(path)
            self.keys = list(keys) if keys is not None else []
            if keys is None:  # a new log
                _write_atomic(self.path, b"")
            self.fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)

        def write(self, key_values: dict[str, Any], key_excluded: dict[str, tuple[str, ...]],
                  step: int = 0) -> None:
            key_values = filter_excluded_keys(key_values, key_excluded, "csv")
            for value in key_values.values():
                for kind, name in ((Video, "video"), (Figure, "figure"), (Image, "image"),
                                   (HParam, "hparam")):
                    if isinstance(value, kind):
                        raise FormatUnsupportedError(["csv"], name)
            extra = sorted(key_values.keys() - set(self.keys))
            if extra:
                header, rows = read_csv_log(self.path)
                if header != self.keys:
                    raise RuntimeError(f"{str(self.path)!r} changed under its logger")
                self.keys += extra
                _write_csv_atomic(self.path, self.keys, [r + [""] * len(extra) for r in rows])
                os.close(self.fd)
                self.fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
            out = io.StringIO()
            csv.writer(out, lineterminator="\n").writerow(
                ["" if key_values.get(k) is None else str(key_values[k]) for k in self.keys])
            data = out.getvalue().encode()
            while data:
                data = data[os.write(self.fd, data):]

        def close(self) -> None:
            if self.fd >= 0:
                os.close(self.fd)
                self.fd = -1

    return CSVLog


def csv_log(path: Path, keys: list[str] | None = None):
    """A progress.csv writer for an SB3 Logger (`_csv_log_class`): a new file, or with `keys`,
    the header of an existing one to append to."""
    return _csv_log_class()(path, keys)


def new_logger(run_dir: Path, stdout: bool):
    """The SB3 logger of a new run: progress.csv (`_csv_log_class`), TensorBoard, stdout."""
    from stable_baselines3.common.logger import HumanOutputFormat, Logger, TensorBoardOutputFormat

    formats = [csv_log(run_dir / "progress.csv"), TensorBoardOutputFormat(str(run_dir))]
    if stdout:
        import sys

        formats.append(HumanOutputFormat(sys.stdout))
    return Logger(str(run_dir), formats)


def resumed_logger(run_dir: Path, steps: int, stdout: bool):
    """An SB3 logger that appends to progress.csv and continues TensorBoard in `run_dir`;
    TensorBoard hides the events after `steps` that a killed segment left behind (the rows of
    progress.csv after `steps` are dropped, and so is a row a kill cut short)."""
    from stable_baselines3.common.logger import HumanOutputFormat, Logger, TensorBoardOutputFormat
    from torch.utils.tensorboard import SummaryWriter

    class PurgingTensorBoard(TensorBoardOutputFormat):
        def __init__(self, folder: Path) -> None:
            self.writer = SummaryWriter(log_dir=str(folder), purge_step=steps + 1)
            self._is_closed = False

    progress = run_dir / "progress.csv"
    header = truncate_csv(progress, "time/total_timesteps", steps) if progress.is_file() else None
    _wait_for_a_later_event_file_name(run_dir)
    formats = [csv_log(progress, header), PurgingTensorBoard(run_dir)]
    if stdout:
        import sys

        formats.append(HumanOutputFormat(sys.stdout))
    return Logger(str(run_dir), formats)


_EVENT_FILE_RE = re.compile(r"^events\.out\.tfevents\.(\d+)\.")


def _wait_for_a_later_event_file_name(run_dir: Path) -> None:
    """TensorBoard reads a run's event files in the order of their names, which begin with the
    second they were created in, then host and pid. A resumed segment's file must sort after the
    killed one's, or TensorBoard applies the purge first and then shows the killed segment's
    events after the resumed ones: so wait (under 2 s) until the clock is past the newest
    existing file's second."""
    import time

    seconds = [int(m.group(1)) for p in run_dir.glob("events.out.tfevents.*")
               if (m := _EVENT_FILE_RE.match(p.name))]
    newest = max(seconds, default=-1)
    if newest - time.time() > 1.0:  # a file from the future (a clock change): waiting would not help
        return
    while int(time.time()) <= newest:
        time.sleep(0.01)


def resume_seed(seed: int, steps: int) -> int:
    """The env seed of a run resumed at `steps`: new episodes, the same for the same resume."""
    return int(np.random.SeedSequence([seed, steps]).generate_state(1)[0])
