"""One-command set-up and entry points: `python3 scripts/dev.py run` and `python3 scripts/dev.py test`.

Creates (or reuses) the virtual environment `.venv` beside the project, installs the project with
its extras (torch 2.13.0 CPU first, so stable-baselines3 does not pull a CUDA build), then runs
the main job (the reference controller on a built-in curve) or the test suite. Installation is
skipped when `pyproject.toml` has not changed since the last install (a hash in `.venv`).

Usage:
    python3 scripts/dev.py run [curve-env run options...]
    python3 scripts/dev.py test [pytest options...]
    python3 scripts/dev.py bench
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VENV = Path(os.environ.get("CURVE_ENV_VENV", ROOT / ".venv"))
EXTRAS = "render,train,dev,bench"
TORCH = "torch==2.13.0"
TEST_ARGS = ["-q", "-m", "not slow", "-p", "no:cacheprovider"]


def _python() -> Path:
    return VENV / "bin" / "python"


def _run(cmd: list[str], **kw) -> None:
    print("+", " ".join(str(c) for c in cmd), flush=True)
    subprocess.run(cmd, check=True, **kw)


def ensure_venv() -> Path:
    """Create `.venv` if needed and install the project into it; return its python."""
    if not _python().exists():
        _run([sys.executable, "-m", "venv", str(VENV)])
    stamp = VENV / ".curve_env_install"
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes() + EXTRAS.encode()).hexdigest()
    if stamp.exists() and stamp.read_text() == digest:
        return _python()
    py = str(_python())
    _run([py, "-m", "pip", "install", "-q", "--upgrade", "pip"])
    _run([py, "-m", "pip", "install", "-q", TORCH])
    _run([py, "-m", "pip", "install", "-q", "-e", f"{ROOT}[{EXTRAS}]"])
    stamp.write_text(digest)
    return _python()


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in {"run", "test", "bench", "setup"}:
        print(__doc__)
        return 2
    cmd, rest = argv[0], argv[1:]
    py = str(ensure_venv())
    env = dict(os.environ, SDL_VIDEODRIVER=os.environ.get("SDL_VIDEODRIVER", "dummy"))
    if cmd == "setup":
        return 0
    if cmd == "run":
        return subprocess.call([py, "-m", "curve_env", "run", *rest], cwd=ROOT, env=env)
    if cmd == "bench":
        return subprocess.call([py, "-m", "benchmarks.throughput", *rest], cwd=ROOT, env=env)
    return subprocess.call([py, "-m", "pytest", *TEST_ARGS, *rest], cwd=ROOT, env=env)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
