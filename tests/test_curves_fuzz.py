"""10,000 Hypothesis examples through `curves.load`: a Curve or a ValueError, never a crash or hang.

The examples run in a subprocess, so a segfault (exit code 139) fails the test instead of killing
pytest; the slowest example's time is printed (never asserted).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = int(__import__("os").environ.get("CURVE_FUZZ_EXAMPLES", 10_000))

RUNNER = r"""
import math, sys, time
from hypothesis import HealthCheck, given, settings, strategies as st
from curve_env import curves

finite = st.floats(-3.0, 3.0, allow_nan=False)
wild = st.one_of(finite, st.floats(allow_nan=True, allow_infinity=True),
                 st.sampled_from([1e300, -1e300, 1e7, 0.0]))
number = st.one_of(wild, st.integers(-5, 5), st.text(max_size=3), st.none(), st.booleans())
point = st.one_of(st.lists(wild, min_size=2, max_size=2), st.lists(number, max_size=3), number)
points = st.one_of(st.lists(point, max_size=12),
                   st.lists(st.tuples(finite, finite).map(list), min_size=3, max_size=40))
expr_atoms = st.sampled_from(["x", "y", "1", "0.5", "(x-1)**2", "(y-0.75)**2", "sqrt(x)",
                              "__import__('os')", "x.real", "[x]", "lambda: 1", "exp(x*50)",
                              "min(x, y)", "abs(", "1/0", "y**-3", "cos", "0"])
expression = st.lists(expr_atoms, min_size=1, max_size=5).map(
    lambda parts: " + ".join(parts) + " - 0.1")
kind = st.sampled_from(["bspline", "polyline", "implicit", "circle", "ellipse", "builtin",
                        "svg", "nonsense", 3, None])
spec = st.fixed_dictionaries(
    {"type": kind},
    optional={
        "points": points,
        "control_points": points,
        "expression": st.one_of(expression, number),
        "center": point,
        "radius": number,
        "name": st.one_of(st.text(max_size=8), number),
        "spacing": number,
        "speed_profile": st.one_of(st.sampled_from(["density", "fast"]), points),
        "closed": st.booleans(),
        "bogus": number,
    },
)

worst = [0.0]

@settings(max_examples=int(sys.argv[1]), deadline=None, database=None, derandomize=True,
          suppress_health_check=list(HealthCheck))
@given(spec)
def fuzz(s):
    t0 = time.perf_counter()
    try:
        c = curves.load(s)
    except ValueError:
        pass
    else:
        if not (math.isfinite(c.length) and c.length > 0):
            raise AssertionError(f"accepted a curve with length {c.length}: {s!r}")
    worst[0] = max(worst[0], time.perf_counter() - t0)

fuzz()
print(f"OK slowest {worst[0]:.3f} s")
"""


def test_loader_fuzz_10000_examples() -> None:
    run = subprocess.run([sys.executable, "-c", RUNNER, str(EXAMPLES)], capture_output=True,
                         text=True, timeout=1500, cwd=ROOT, check=False)
    assert run.returncode == 0, f"exit {run.returncode}: {run.stdout[-1500:]} {run.stderr[-3000:]}"
    assert run.stdout.startswith("OK"), run.stdout[-1500:]
    print(run.stdout.strip())
