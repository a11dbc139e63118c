"""Worst-case cost of `curves.load` on hostile input: wall time and peak RSS, one fresh process
per case (RLIMIT_AS 4 GB, a timeout), so a regression is reported instead of taking the machine.

Run from the repo root: `python tests/data/measure_hostile.py [PYTHONPATH_ROOT] [TIMEOUT_S]`
(default: this checkout, 120 s). Peak RSS is ru_maxrss before -> after the load [MB]; the
before value is the imports. Not a test: it prints a table, it asserts nothing.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
from test_curves_malformed import accordion

RUN = r"""
import resource, sys, time
import numpy as np
resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))
from curve_env import curves
arg = sys.argv[1]
src = eval(arg[1:]) if arg.startswith("=") else arg
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0 = time.perf_counter()
try:
    c = curves.load(src)
    out = f"accepted, M={len(c.vertices)}"
except ValueError as e:
    out = "ValueError: " + " ".join(str(e).split())[:80]
except BaseException as e:
    out = f"{type(e).__name__}: {str(e)[:60]}"
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(f"{time.perf_counter() - t0:.3f}\t{base / 1024:.0f}->{peak / 1024:.0f}\t{out}")
"""


def make_cases(d: Path) -> dict[str, str]:
    """Hostile inputs written into `d`: name -> path, or '=python expression' of a spec."""
    corpus = HERE / "malformed"
    cases = {n: str(corpus / n) for n in (
        "svg_quad_bomb.svg", "svg_cubic_bomb.svg", "svg_arc_bomb.svg", "spacing_huge_int.json",
        "spacing_5000_digits.json", "expr_power_tower.json", "expr_literal_400_digits.json",
        "expr_many_operations.json", "implicit_resolution_too_costly.json",
        "builtin_spacing_twice.json", "svg_transform_outside.svg", "name_too_long.json")}

    def put(name: str, text: str | bytes) -> None:
        (d / name).write_bytes(text if isinstance(text, bytes) else text.encode())
        cases[name] = str(d / name)

    os.mkfifo(d / "fifo.csv")
    cases["fifo.csv"] = str(d / "fifo.csv")
    (d / "zero.json").symlink_to("/dev/zero")
    cases["zero.json"] = str(d / "zero.json")
    for name, target in (("zero", "/dev/zero"), ("urandom", "/dev/urandom"), ("fifo", "fifo.csv")):
        put(f"spec_{name}.json", json.dumps({"type": "svg", "path": target}))
    with open(d / "sparse.json", "wb") as f:
        f.truncate(20_000_001)
    cases["sparse.json"] = str(d / "sparse.json")
    rng = np.random.default_rng(0)
    put("poly_1e6.json", json.dumps({"type": "polyline",
                                     "points": (0.5 + rng.random((10**6, 2))).round(5).tolist()}))
    n = (20_000_000 - 60) // 4
    put("lists_20MB.json", '{"type": "polyline", "points": [' + ",".join(["[]"] * n) + "]}")
    put("floats_20MB.json", '{"type": "polyline", "points": [' + ",".join(["1.1"] * n) + "]}")
    put("rows_200001.csv", "1,1\n" * 200_001)
    put("huge_field.csv", "0.5,0.5\n" + "1" * 200_000 + ",1\n1.0,1.0\n")
    for cross in (False, True):
        np.savetxt(d / f"accordion_{cross}.csv", accordion(99_998, 1e-6, cross), delimiter=",")
        cases[f"accordion_200k_{'crossing' if cross else 'simple'}.csv"] = str(
            d / f"accordion_{cross}.csv")
    t = np.linspace(0, 2 * np.pi, 200_000, endpoint=False)
    np.savetxt(d / "circle_200k.csv", np.c_[1 + 0.5 * np.cos(t), 0.75 + 0.5 * np.sin(t)],
               delimiter=",")
    cases["circle_200k.csv"] = str(d / "circle_200k.csv")
    put("bom.csv", b"\xef\xbb\xbf0.5,0.5\n1.5,0.5\n1.5,1.0\n0.5,1.0\n")
    put("cr_only.csv", "0.5,0.5\r1.5,0.5\r1.5,1.0\r0.5,1.0\r")
    cases["array_1e7"] = "={'type': 'polyline', 'points': np.zeros((10**7, 2))}"
    cases["dense_cluster_200k"] = (
        "={'type': 'polyline', 'points': np.vstack([np.c_[np.linspace(0.3, 0.31, 199_996),"
        " np.full(199_996, 0.3)], [[1.7, 0.3], [1.7, 1.2], [0.3, 1.2]]])}")
    return cases


def main() -> None:
    root = sys.argv[1] if len(sys.argv) > 1 else str(HERE.parent.parent)
    timeout = float(sys.argv[2]) if len(sys.argv) > 2 else 120.0
    with tempfile.TemporaryDirectory() as tmp:
        cases = make_cases(Path(tmp))
        for name, arg in cases.items():
            try:
                r = subprocess.run([sys.executable, "-c", RUN, arg], capture_output=True,
                                   text=True, timeout=timeout, cwd=tmp, check=False,
                                   env={**os.environ, "PYTHONPATH": root})
                line = r.stdout.strip() or f"-\t-\tcrashed, exit {r.returncode}"
            except subprocess.TimeoutExpired:
                line = f">{timeout:.0f}\t-\ttimeout (killed)"
            print(f"{name}\t{line}", flush=True)


if __name__ == "__main__":
    main()
