"""10,000 Hypothesis examples through `curves.load`: a Curve or a ValueError, never a crash or hang.

Spec dicts mix odd values everywhere: NaN, inf, subnormals, ints beyond the float range and
beyond Python's digit limit, repeated builtin keys, devices as SVG paths. The examples run in a
subprocess limited to 2 GB of address space, so a segfault (exit code 139) or a runaway
allocation fails the test instead of killing pytest; the slowest example's time is printed
(never asserted).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = int(__import__("os").environ.get("CURVE_FUZZ_EXAMPLES", 10_000))

RUNNER = r"""
import math, resource, sys, time
resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))
from hypothesis import HealthCheck, given, settings, strategies as st
from curve_env import curves

finite = st.floats(-3.0, 3.0, allow_nan=False)
huge = st.one_of(st.integers(-10**400, 10**400),
                 st.sampled_from([10**400, -10**400, 10**5000, 2**63]))
wild = st.one_of(finite, st.floats(allow_nan=True, allow_infinity=True),
                 st.sampled_from([1e300, -1e300, 1e7, 0.0, 5e-324, 1e-300]), huge)
number = st.one_of(wild, st.integers(-5, 5), st.text(max_size=3), st.none(), st.booleans())
point = st.one_of(st.lists(wild, min_size=2, max_size=2), st.lists(number, max_size=3), number)
points = st.one_of(st.lists(point, max_size=12),
                   st.lists(st.tuples(finite, finite).map(list), min_size=3, max_size=40))
expr_atoms = st.sampled_from(["x", "y", "1", "0.5", "(x-1)**2", "(y-0.75)**2", "sqrt(x)",
                              "__import__('os')", "x.real", "[x]", "lambda: 1", "exp(x*50)",
                              "min(x, y)", "abs(", "1/0", "y**-3", "cos", "0", "10**10**10",
                              "x**1e300", "1e400", "9" * 400, "(-8)**(1/3)", "2**-1075"])
expression = st.lists(expr_atoms, min_size=1, max_size=5).map(
    lambda parts: " + ".join(parts) + " - 0.1")
kind = st.sampled_from(["bspline", "polyline", "implicit", "circle", "ellipse", "builtin",
                        "svg", "rounded_rectangle", "nonsense", 3, None])
spec = st.fixed_dictionaries(
    {"type": kind},
    optional={
        "points": points,
        "control_points": points,
        "expression": st.one_of(expression, number),
        "center": point,
        "radius": number,
        "name": st.one_of(st.sampled_from(["circle", "flower", "parametric_loop", "implicit_loop"]),
                          st.text(max_size=8), number),
        "spacing": number,
        "speed_profile": st.one_of(st.sampled_from(["density", "fast"]), points),
        "closed": st.booleans(),
        "bogus": number,
        "degree": number,
        "bounds": st.lists(number, max_size=5),
        "resolution": number,
        "semi_axes": point,
        "angle": number,
        "params": st.dictionaries(
            st.sampled_from(["radius", "amplitude", "petals", "spacing", "name", "exponent",
                             "center", "speed_profile", "bogus"]),
            st.one_of(number, point), max_size=3),
        "path": st.sampled_from(["/dev/zero", "/dev/null", ".", "missing.svg", "/proc/self/mem"]),
        "scale": number,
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
