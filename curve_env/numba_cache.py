"""numba's on-disk cache kept in step with the sources.

numba's `cache=True` keys a compiled function by the stamp of its own source file only: a
kernel that calls a compiled function of another module keeps running the old callee after that
module changes (numba documents this: changes in other files are not detected). Here that is
`baselines.arenas.arenas_step` calling `baselines.fastpath.policy_step`, and the kernels of
`curve_env` that call each other across modules. An upgrade or an edit could then run stale
code with no error.

`refresh` runs when `curve_env` is imported: it hashes the sources of the packages whose
kernels call each other (`curve_env`, and `baselines` beside it) and, when the hash differs from
the one it stored last time, deletes their cached compilations (`*.nbi`, `*.nbc` in the
packages' `__pycache__` folders, or their entries under NUMBA_CACHE_DIR), so every kernel is
compiled afresh once. Hashing ~0.7 MB of sources takes a few ms.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
from pathlib import Path

STAMP = "numba_sources.sha256"
"""the file, in curve_env's cache folder, holding the sources' hash of the last refresh"""
PACKAGES = ("curve_env", "baselines")
"""packages whose compiled kernels call each other"""


def package_dirs() -> list[Path]:
    """The source folders of PACKAGES that are importable (without importing them)."""
    dirs = [Path(__file__).resolve().parent]  # curve_env
    for name in PACKAGES[1:]:
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.submodule_search_locations:
            dirs.append(Path(next(iter(spec.submodule_search_locations))).resolve())
    return dirs


def source_hash(dirs: list[Path]) -> str:
    """sha256 over every .py file below `dirs` (relative names and contents, sorted)."""
    h = hashlib.sha256()
    for d in dirs:
        for path in sorted(d.rglob("*.py")):
            h.update(str(path.relative_to(d.parent)).encode())
            h.update(b"\0")
            h.update(path.read_bytes())
            h.update(b"\0")
    return h.hexdigest()


def _cache_files(dirs: list[Path], cache_root: str | None) -> list[Path]:
    """The cached compilations of the kernels below `dirs`."""
    if cache_root:
        root = Path(cache_root)
        names = {d.name for d in dirs}
        return [p for p in root.rglob("*.nb[ic]") if names & set(p.relative_to(root).parts)]
    return [p for d in dirs for p in d.rglob("__pycache__/*.nb[ic]")]


def refresh(dirs: list[Path] | None = None, cache_root: str | None = None) -> int:
    """Delete the cached compilations of `dirs` (default: `package_dirs()`) if their sources
    changed since the last call; returns how many files were deleted. `cache_root`: numba's
    NUMBA_CACHE_DIR (default: the environment's). Unwritable folders are left as they are."""
    dirs = package_dirs() if dirs is None else [Path(d) for d in dirs]
    if not dirs:
        return 0
    if cache_root is None:
        cache_root = os.environ.get("NUMBA_CACHE_DIR") or None
    stamp_dir = Path(cache_root) if cache_root else dirs[0] / "__pycache__"
    stamp = stamp_dir / STAMP
    digest = source_hash(dirs)
    try:
        if stamp.read_text() == digest:
            return 0
    except OSError:
        pass
    removed = 0
    for path in _cache_files(dirs, cache_root):
        try:
            path.unlink()
            removed += 1
        except OSError:
            pass
    try:
        stamp_dir.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
    except OSError:
        pass
    return removed
