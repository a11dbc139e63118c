"""Every file of the malformed corpus (tests/data/malformed) makes `load` raise a clear ValueError.

Files are loaded in subprocesses, about 35 per process, so a segfault or hang fails the test
instead of killing the run; each file's load time is reported (never asserted).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

CORPUS = Path(__file__).resolve().parent / "data" / "malformed"
MANIFEST = json.loads((CORPUS / "MANIFEST.json").read_text(encoding="utf-8"))
BATCH = 35
TIMEOUT = 60.0
"""seconds per batch: generous, only there to catch hangs"""

RUNNER = r"""
import sys, time
from curve_env import curves
for path in sys.argv[1:]:
    name = path.rsplit("/", 1)[-1]
    t0 = time.perf_counter()
    try:
        curves.load(path)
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


@pytest.mark.parametrize("batch", BATCHES, ids=[f"{b[0]}..{b[-1]}" for b in BATCHES])
def test_malformed_files_raise_value_error(batch: list[str]) -> None:
    run = subprocess.run(
        [sys.executable, "-c", RUNNER, *(str(CORPUS / n) for n in batch)],
        check=False,
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
        cwd=Path(__file__).resolve().parent.parent,
    )
    assert run.returncode == 0, f"runner crashed ({run.returncode}): {run.stderr[-2000:]}"
    lines = [line.split("\t", 3) for line in run.stdout.splitlines()]
    results = {name: (kind, float(seconds), msg) for kind, name, seconds, msg in lines}
    assert sorted(results) == sorted(batch)
    slowest = max(results.items(), key=lambda kv: kv[1][1])
    print(f"slowest: {slowest[0]} {slowest[1][1]:.3f} s")
    problems = []
    for name in batch:
        kind, _, msg = results[name]
        word = MANIFEST[name].lower()
        if kind != "VALUEERROR" or word not in msg.lower():
            problems.append(f"{name}: {kind} {msg!r} (expected a ValueError mentioning {word!r})")
    assert not problems, "\n".join(problems)
