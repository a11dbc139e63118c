"""Every file of the malformed corpus (tests/data/malformed) makes `load` raise a clear ValueError.

Files are loaded in subprocesses, about 35 per process, each limited to MEMORY_LIMIT of address
space and TIMEOUT seconds, so a segfault, hang or runaway allocation fails the test instead of
killing the run; each file's load time is reported (never asserted). Inputs that cannot live in
the corpus (devices, FIFOs, directories, files of several MB) are made at test time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from curve_env.curves.io import MAX_FILE_BYTES
from curve_env.curves.validate import MAX_VERTICES

CORPUS = Path(__file__).resolve().parent / "data" / "malformed"
MANIFEST = json.loads((CORPUS / "MANIFEST.json").read_text(encoding="utf-8"))
BATCH = 35
TIMEOUT = 60.0
"""seconds per batch: generous, only there to catch hangs"""
MEMORY_LIMIT = 2 << 30
"""address space of a runner [bytes] (RLIMIT_AS): an allocation beyond it is a MemoryError"""

RUNNER = r"""
import resource, sys, time
import numpy as np
resource.setrlimit(resource.RLIMIT_AS, (int(sys.argv[1]),) * 2)
from curve_env import curves
for arg in sys.argv[2:]:
    name, _, code = arg.partition("=")  # "name=python expression" or a path
    source = eval(code) if code else arg
    name = name.rsplit("/", 1)[-1]
    t0 = time.perf_counter()
    try:
        curves.load(source)
    except ValueError as exc:
        kind, msg = "VALUEERROR", " ".join(str(exc).split())
    except BaseException as exc:
        kind, msg = "OTHER", f"{type(exc).__name__}: {exc}"
    else:
        kind, msg = "ACCEPTED", ""
    print(f"{kind}\t{name}\t{time.perf_counter() - t0:.3f}\t{msg}", flush=True)
"""


def test_corpus_is_large_and_complete() -> None:
    names = sorted(p.name for p in CORPUS.iterdir() if p.name != "MANIFEST.json")
    assert len(names) >= 100
    assert names == sorted(MANIFEST)


BATCHES = [sorted(MANIFEST)[i : i + BATCH] for i in range(0, len(MANIFEST), BATCH)]


def _run(args: list[str], expect: dict[str, str]) -> None:
    """Load every `args` entry in one limited runner; each must raise naming its `expect` word."""
    try:
        run = subprocess.run(
            [sys.executable, "-c", RUNNER, str(MEMORY_LIMIT), *args],
            check=False,
            capture_output=True,
            text=True,
            timeout=TIMEOUT,
            cwd=Path(__file__).resolve().parent.parent,
        )
    except subprocess.TimeoutExpired as exc:
        done = (exc.stdout or b"").decode(errors="replace").splitlines()
        pytest.fail(f"runner timed out after {len(done)} of {len(args)} inputs: {done[-1:]}")
    assert run.returncode == 0, f"runner crashed ({run.returncode}): {run.stderr[-2000:]}"
    lines = [line.split("\t", 3) for line in run.stdout.splitlines()]
    results = {name: (kind, float(seconds), msg) for kind, name, seconds, msg in lines}
    assert sorted(results) == sorted(expect)
    slowest = max(results.items(), key=lambda kv: kv[1][1])
    print(f"slowest: {slowest[0]} {slowest[1][1]:.3f} s")
    problems = []
    for name, word in expect.items():
        kind, _, msg = results[name]
        if kind != "VALUEERROR" or word.lower() not in msg.lower():
            problems.append(f"{name}: {kind} {msg!r} (expected a ValueError mentioning {word!r})")
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("batch", BATCHES, ids=[f"{b[0]}..{b[-1]}" for b in BATCHES])
def test_malformed_files_raise_value_error(batch: list[str]) -> None:
    _run([str(CORPUS / n) for n in batch], {n: MANIFEST[n] for n in batch})


def accordion(n_lines: int, gap: float, cross: bool) -> np.ndarray:
    """A closed zigzag of `n_lines` 1.6 m lines `gap` [m] apart (2 n_lines + 2 vertices): so
    unevenly spaced that the neighbour search would test ~n_lines^2 pairs; with `cross`, the
    return leg cuts through the middle lines."""
    y = 0.3 + gap * np.arange(n_lines)
    x0 = np.where(np.arange(n_lines) % 2 == 0, 0.2, 1.8)
    pts = np.stack([np.stack([x0, y], 1), np.stack([2.0 - x0, y], 1)], 1).reshape(-1, 2)
    top = y[-1] + 0.1
    back = 1.0 if cross else 0.1
    end = pts[-1, 0]
    return np.vstack([pts, [[end, top], [back, top], [back, 0.2]]])


def test_hostile_inputs_made_at_test_time(tmp_path: Path) -> None:
    """Devices, FIFOs, directories, oversized files and point lists, and a polyline whose
    self-intersection check would be quadratic: each a ValueError within the limits."""
    cases: dict[str, tuple[str, str]] = {}  # name -> (runner argument, expected word)

    def link(name: str, target: str) -> None:
        (tmp_path / name).symlink_to(target)
        cases[name] = (str(tmp_path / name), "regular file")

    link("zero.json", "/dev/zero")
    link("urandom.svg", "/dev/urandom")
    os.mkfifo(tmp_path / "fifo.csv")
    cases["fifo.csv"] = (str(tmp_path / "fifo.csv"), "regular file")
    (tmp_path / "folder.json").mkdir()
    cases["folder.json"] = (str(tmp_path / "folder.json"), "regular file")
    for name, target in (("spec_zero", "/dev/zero"), ("spec_urandom", "/dev/urandom"),
                         ("spec_fifo", "fifo.csv"), ("spec_folder", "folder.json")):
        (tmp_path / f"{name}.json").write_text(json.dumps({"type": "svg", "path": target}))
        cases[f"{name}.json"] = (str(tmp_path / f"{name}.json"), "'path'")
    with open(tmp_path / "sparse.json", "wb") as f:
        f.truncate(MAX_FILE_BYTES + 1)
    cases["sparse.json"] = (str(tmp_path / "sparse.json"), "bytes")
    (tmp_path / "rows.csv").write_text("1,1\n" * (MAX_VERTICES + 1))
    cases["rows.csv"] = (str(tmp_path / "rows.csv"), "cap")
    (tmp_path / "points.json").write_text(
        json.dumps({"type": "polyline", "points": [[1, 1]] * (MAX_VERTICES + 1)})
    )
    cases["points.json"] = (str(tmp_path / "points.json"), "cap")
    (tmp_path / "lists.json").write_text(  # millions of objects before any key is seen
        '{"type": "polyline", "points": [' + ",".join(["[]"] * 3_000_000) + "]}"
    )
    cases["lists.json"] = (str(tmp_path / "lists.json"), "arrays")
    (tmp_path / "field.csv").write_text("0.5,0.5\n" + "1" * 200_000 + ",1\n1.0,1.0\n")
    cases["field.csv"] = (str(tmp_path / "field.csv"), "csv")
    for name, code, word in (
        ("array_1e7", "{'type': 'polyline', 'points': np.zeros((10**7, 2))}", "cap"),
        ("list_1e6", "{'type': 'bspline', 'points': [[1.0, 1.0]] * 10**6}", "cap"),
        ("profile_1e6", "{'type': 'circle', 'speed_profile': [[0, 1]] * 10**6}", "cap"),
        ("nul_in_path", "{'type': 'svg', 'path': 'a' + chr(0) + '.svg'}", "'path'"),
    ):
        cases[name] = (f"{name}={code}", word)
    for name, cross, word in (("accordion", False, "area"),
                              ("accordion_crossing", True, "intersects")):
        path = tmp_path / f"{name}.csv"
        np.savetxt(path, accordion(20_000, 1e-5, cross), delimiter=",")
        cases[name + ".csv"] = (str(path), word)
    _run([arg for arg, _ in cases.values()], {n: w for n, (_, w) in cases.items()})
