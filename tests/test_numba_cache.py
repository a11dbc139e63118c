"""numba's cache in step with the sources (`curve_env.numba_cache`): a kernel calling a
compiled function of another file must not keep the old callee after that file changed."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

from curve_env import numba_cache


def _package(root: Path) -> Path:
    pkg = root / "pkg"
    (pkg / "__pycache__").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "callee.py").write_text("X = 1\n")
    return pkg


def test_refresh_deletes_cached_kernels_only_when_a_source_changed(tmp_path):
    pkg = _package(tmp_path)
    cached = pkg / "__pycache__" / "caller.f-3.py311.nbi"
    cached.write_text("")
    other = pkg / "__pycache__" / "callee.cpython-311.pyc"
    other.write_text("")
    assert numba_cache.refresh([pkg], cache_root="") == 1  # no stamp yet: start afresh
    assert not cached.exists() and other.exists()
    cached.write_text("")
    assert numba_cache.refresh([pkg], cache_root="") == 0  # nothing changed: kept
    assert cached.exists()
    (pkg / "callee.py").write_text("X = 2\n")
    assert numba_cache.refresh([pkg], cache_root="") == 1  # another file changed: deleted
    assert not cached.exists() and other.exists()


def test_refresh_under_numba_cache_dir_touches_only_our_packages(tmp_path):
    pkg = _package(tmp_path / "src")
    root = tmp_path / "cache"
    ours = root / "x_src_pkg" / "pkg" / "caller.f-3.py311.nbc"
    theirs = root / "elsewhere" / "lib.g-1.py311.nbc"
    for f in (ours, theirs):
        f.parent.mkdir(parents=True)
        f.write_text("")
    assert numba_cache.refresh([pkg], cache_root=str(root)) == 1
    assert not ours.exists() and theirs.exists()
    assert (root / numba_cache.STAMP).read_text() == numba_cache.source_hash([pkg])


def test_a_changed_callee_in_another_file_is_recompiled(tmp_path):
    """The numba limitation itself, and the fix: `caller` (cache=True) calls `callee` of another
    module; after callee.py changes, plain numba still returns the old value, `refresh` the
    new one."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "caller.py").write_text(textwrap.dedent("""
        import numba
        from pkg.callee import value

        @numba.njit(cache=True)
        def caller():
            return value()
    """))
    run = textwrap.dedent("""
        import sys
        from pathlib import Path
        if sys.argv[1] == "refresh":
            from curve_env.numba_cache import refresh
            refresh([Path(sys.argv[2]) / "pkg"], cache_root="")
        from pkg.caller import caller
        print(caller())
    """)

    def call(mode: str, value: int) -> str:
        (pkg / "callee.py").write_text(
            f"import numba\n\n\n@numba.njit(cache=True)\ndef value():\n    return {value}\n")
        # no .pyc: Python checks one against its source by size and whole seconds, and the
        # sources of 2 and 3 have one size and may be written within a second
        env = {"PYTHONPATH": f"{tmp_path}:{Path(numba_cache.__file__).parents[1]}",
               "NUMBA_NUM_THREADS": "1", "PYTHONDONTWRITEBYTECODE": "1"}
        out = subprocess.run([sys.executable, "-c", run, mode, str(tmp_path)], env=env,
                             capture_output=True, text=True, check=True)
        return out.stdout.strip()

    assert call("plain", 1) == "1"
    assert call("plain", 2) == "1"  # numba's limitation: the stale callee
    assert call("refresh", 3) == "3"  # refreshed: compiled afresh
