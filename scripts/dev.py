"""One-command set-up and entry points: `python3 scripts/dev.py run` and `python3 scripts/dev.py test`.

Creates (or reuses) the virtual environment `.venv` beside the project and installs into it the
exact versions the test suite passed with: `locks/dev.txt`, a hash-checked lock made by
`uv pip compile --generate-hashes` from the tested environment (pip installs it with
`--require-hashes --no-deps`, so nothing else is resolved; torch is the CPU build 2.13.0+cpu, so
stable-baselines3 never pulls a CUDA build). Then the project itself (editable, without its
dependencies) and `pip check`. Installation is skipped while the lock and `pyproject.toml` are
unchanged since the last install (a hash kept in the venv).

Usage:
    python3 scripts/dev.py run [curve-env run options...]   the main job (reference controller)
    python3 scripts/dev.py test [pytest options...]         the test suite, on the lock
    python3 scripts/dev.py test --latest [pytest options]   the suite on the newest releases that
                                                            pyproject.toml allows (.venv-latest),
                                                            with the drift from the lock printed
    python3 scripts/dev.py test --floors [pytest options]   the suite on the lowest versions that
                                                            pyproject.toml allows (.venv-floors)
    python3 scripts/dev.py bench [options...]               benchmarks.throughput
    python3 scripts/dev.py setup                            install only
    python3 scripts/dev.py lock [--rllib]                   rewrite locks/dev.txt from the
                                                            current .venv (after the suite passed;
                                                            --rllib: locks/rllib.txt from
                                                            .venv-rllib)
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LOCK = ROOT / "locks" / "dev.txt"
RLLIB_LOCK = ROOT / "locks" / "rllib.txt"
"""the RLlib venv's lock (Ray 2.60 pins gymnasium 1.2.2), installed by scripts/ci_rllib.sh"""
RLLIB_VENV = Path(os.environ.get("CURVE_ENV_RLLIB_VENV", ROOT / ".venv-rllib"))
VENV = Path(os.environ.get("CURVE_ENV_VENV", ROOT / ".venv"))
LATEST_VENV = Path(os.environ.get("CURVE_ENV_LATEST_VENV", ROOT / ".venv-latest"))
FLOORS_VENV = Path(os.environ.get("CURVE_ENV_FLOORS_VENV", ROOT / ".venv-floors"))
EXTRAS = os.environ.get("CURVE_ENV_EXTRAS", "render,train,dev,bench,clients,export")
PIP = "pip==26.3.1"
"""the pip the lock was made and tested with (it installs the lock)"""
TORCH = "torch==2.13.0"
"""the CPU wheel on this kind of machine; installed first on the --latest path"""
UV = "uv==0.13.8"
"""the lock tool (in the dev extra, so in the lock too)"""
WHEELS = Path("/opt/wheels")
"""where this kind of machine keeps the torch CPU wheel (pip's find-links); given to uv, which does
not read pip's configuration"""
TEST_ARGS = ["-q", "-m", "not slow", "-p", "no:cacheprovider"]


def _run(cmd: list[str], **kw) -> None:
    print("+", " ".join(str(c) for c in cmd), flush=True)
    subprocess.run(cmd, check=True, **kw)


def _python(venv: Path) -> Path:
    return venv / "bin" / "python"


def _find_links() -> list[str]:
    return ["--find-links", str(WHEELS)] if WHEELS.is_dir() else []


def _fresh(venv: Path, digest: str) -> tuple[str, Path] | None:
    """The venv's python if its install stamp matches `digest`, else None (creating the venv)."""
    if not _python(venv).exists():
        _run([sys.executable, "-m", "venv", str(venv)])
    stamp = venv / ".curve_env_install"
    if stamp.exists() and stamp.read_text() == digest:
        return None
    return str(_python(venv)), stamp


def ensure_locked() -> Path:
    """`.venv` holding exactly `locks/dev.txt` plus the project (editable); its python."""
    digest = hashlib.sha256(LOCK.read_bytes() + (ROOT / "pyproject.toml").read_bytes()
                            + PIP.encode()).hexdigest()
    todo = _fresh(VENV, digest)
    if todo is None:
        return _python(VENV)
    py, stamp = todo
    _run([py, "-m", "pip", "install", "-q", PIP])
    _run([py, "-m", "pip", "install", "-q", "--require-hashes", "--no-deps", "-r", str(LOCK)])
    _run([py, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "-e", str(ROOT)])
    _run([py, "-m", "pip", "check"])
    stamp.write_text(digest)
    return _python(VENV)


def ensure_latest() -> Path:
    """`.venv-latest` with the newest releases pyproject.toml allows; prints the drift from the lock."""
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    todo = _fresh(LATEST_VENV, digest)
    py = str(_python(LATEST_VENV))
    if todo is not None:
        _run([py, "-m", "pip", "install", "-q", "--upgrade", "pip"])
        _run([py, "-m", "pip", "install", "-q", TORCH])
        _run([py, "-m", "pip", "install", "-q", "--upgrade", "--upgrade-strategy", "eager",
              "-e", f"{ROOT}[{EXTRAS}]"])
        todo[1].write_text(digest)
    print_drift(py)
    return _python(LATEST_VENV)


def ensure_floors() -> Path:
    """`.venv-floors` with the lowest versions pyproject.toml allows for each direct dependency
    (uv's `--resolution lowest-direct`); checks that the floors are honest."""
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes() + b"floors").hexdigest()
    todo = _fresh(FLOORS_VENV, digest)
    if todo is not None:
        py, stamp = todo
        _run([py, "-m", "pip", "install", "-q", PIP, UV])
        with tempfile.TemporaryDirectory() as tmp:
            floors = Path(tmp) / "floors.txt"
            extras = [a for e in EXTRAS.split(",") for a in ("--extra", e)]
            _run([str(FLOORS_VENV / "bin" / "uv"), "pip", "compile", str(ROOT / "pyproject.toml"),
                  *extras, "--resolution", "lowest-direct", "--python-version", "3.11",
                  *_find_links(), "--no-header", "-o", str(floors)])
            _run([py, "-m", "pip", "install", "-q", "--no-deps", "-r", str(floors)])
        _run([py, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "-e", str(ROOT)])
        _run([py, "-m", "pip", "check"])
        stamp.write_text(digest)
    print_drift(str(_python(FLOORS_VENV)))
    return _python(FLOORS_VENV)


def _pins(lines: list[str]) -> dict[str, str]:
    out = {}
    for line in lines:
        line = line.strip()
        if "==" in line and not line.startswith(("#", "-")):
            name, version = line.split("==", 1)
            out[name.lower().replace("_", "-")] = version.split()[0].rstrip("\\").strip()
    return out


def print_drift(py: str) -> None:
    """Packages whose version in the venv of `py` differs from the lock."""
    installed = _pins(subprocess.run([py, "-m", "pip", "freeze", "--exclude-editable"],
                                     check=True, capture_output=True, text=True).stdout.splitlines())
    locked = _pins(LOCK.read_text().splitlines())
    drift = [(n, locked.get(n, "-"), v) for n, v in sorted(installed.items()) if locked.get(n) != v]
    print(f"drift from {LOCK.relative_to(ROOT)}: {len(drift)} packages (name: lock -> installed)")
    for name, old, new in drift:
        print(f"  {name}: {old} -> {new}")


def write_lock(venv: Path = VENV, lock: Path = LOCK) -> int:
    """Rewrite `lock` from the packages installed in `venv` (run after the suite passed there)."""
    py = str(_python(venv))
    frozen = subprocess.run([py, "-m", "pip", "freeze", "--exclude-editable"], check=True,
                            capture_output=True, text=True).stdout
    uv = venv / "bin" / "uv"
    if not uv.exists():
        _run([py, "-m", "pip", "install", "-q", UV])
    with tempfile.TemporaryDirectory() as tmp:
        pins = Path(tmp) / "tested.txt"
        pins.write_text(frozen)
        lock.parent.mkdir(exist_ok=True)
        _run([str(uv), "pip", "compile", str(pins), "--generate-hashes", "--no-header",
              "--annotation-style", "line", "--python-version", "3.11",
              *_find_links(), "-o", str(lock)])
    body = lock.read_text().replace(f"-r {pins}", "the tested venv")
    lock.write_text(
        "# The exact versions the test suite passed with (python 3.11, linux x86_64), made by\n"
        f"# `python3 scripts/dev.py lock{' --rllib' if lock == RLLIB_LOCK else ''}` (uv pip compile "
        "--generate-hashes over the tested venv's pip freeze).\n"
        "# Installed with pip --require-hashes --no-deps (scripts/dev.py, scripts/ci_rllib.sh).\n"
        "# torch is the CPU build 2.13.0+cpu: pip finds it through the machine's find-links.\n"
        + body)
    print(f"wrote {lock.relative_to(ROOT)}: {len(_pins(body.splitlines()))} packages")
    return 0


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in {"run", "test", "bench", "setup", "lock"}:
        print(__doc__)
        return 2
    cmd, rest = argv[0], argv[1:]
    if cmd == "lock":
        return write_lock(RLLIB_VENV, RLLIB_LOCK) if "--rllib" in rest else write_lock()
    which = {"--latest": ensure_latest, "--floors": ensure_floors}
    chosen = [a for a in rest if a in which]
    rest = [a for a in rest if a not in which]
    if len(chosen) > 1:
        print("error: give at most one of --latest, --floors", file=sys.stderr)
        return 2
    py = str(which[chosen[0]]() if chosen else ensure_locked())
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
