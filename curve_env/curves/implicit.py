"""ImplicitCurve: the traced zero level set of f(x, y), keeping f and grad f (paper Sec. II)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import contourpy
import numpy as np
from numpy.typing import ArrayLike, NDArray

from curve_env.curves.base import Curve, SpeedProfile
from curve_env.curves.expr import compile_expression
from curve_env.curves.parametric import MAX_SAMPLES, MAX_STEP, SAGITTA
from curve_env.curves.validate import CurveError, check_coordinates, real, shown

ARENA_BOUNDS = (0.0, 0.0, 2.0, 1.5)
"""default tracing window xmin, ymin, xmax, ymax [m]"""
DEFAULT_RESOLUTION = 400
"""default grid cells along the longer side of the tracing window"""
_NEWTON_STEPS = 6
MAX_GRID_WORK = 150_000_000
"""most (grid points x expression operations) for tracing an expression (measured: up to
3.3 s for a 200-operation expression with sines at resolution 1000)"""


class ImplicitCurve(Curve):
    """A Curve traced from f(x, y) = 0; `value` and `gradient` give f and grad f anywhere.

    The sign convention of f is the user's (the paper takes f > 0 outside); `project` gives the
    geometric signed distance, > 0 outside, whatever f's sign.
    """

    def __init__(self, vertices: ArrayLike, f: Callable, **kwargs: Any) -> None:
        super().__init__(vertices, **kwargs)
        self._f = f
        lo = min(self.bounds[2] - self.bounds[0], self.bounds[3] - self.bounds[1])
        self._step = 1e-6 * max(lo, 1e-3)  # finite-difference step [m]

    def value(self, points: ArrayLike) -> NDArray[np.float64]:
        """f at `points` (n, 2) [m] -> (n,)."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        return _call(self._f, p[:, 0], p[:, 1])

    def gradient(self, points: ArrayLike) -> NDArray[np.float64]:
        """grad f at `points` (n, 2) [m] -> (n, 2), by central differences."""
        p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        return _gradient(self._f, p, self._step)


def _call(f: Callable, x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """f over arrays x, y (same shape); a scalar-only f is called point by point."""
    out = None
    try:
        with np.errstate(all="ignore"):
            out = np.asarray(f(x, y), dtype=np.float64)
    except Exception:  # noqa: BLE001 -- a scalar-only f fails on arrays in arbitrary ways; retried per point below
        out = None
    if out is None or out.shape != x.shape:
        try:
            with np.errstate(all="ignore"):
                out = np.array(
                    [float(f(float(a), float(b))) for a, b in zip(x.ravel(), y.ravel())]
                ).reshape(x.shape)
        except Exception as exc:
            raise CurveError(f"f(x, y) failed or did not return a number: {exc}") from exc
    return out


def _gradient(f: Callable, p: NDArray[np.float64], step: float) -> NDArray[np.float64]:
    x, y = p[:, 0], p[:, 1]
    gx = (_call(f, x + step, y) - _call(f, x - step, y)) / (2 * step)
    gy = (_call(f, x, y + step) - _call(f, x, y - step)) / (2 * step)
    return np.stack([gx, gy], axis=1)


def _newton(f: Callable, p: NDArray[np.float64], step: float, where: str) -> NDArray[np.float64]:
    """Move points `p` (n, 2) onto f = 0 along grad f."""
    for _ in range(_NEWTON_STEPS):
        v = _call(f, p[:, 0], p[:, 1])
        g = _gradient(f, p, step)
        g2 = (g * g).sum(axis=1)
        bad = ~(np.isfinite(v) & np.isfinite(g2) & (g2 > 0))
        if bad.any():
            i = int(np.argmax(bad))
            raise CurveError(
                f"{where}: f or its gradient is zero or not finite near {p[i].round(6).tolist()}"
            )
        p = p - (v / g2)[:, None] * g
    check_coordinates(p, f"{where}: refined point")
    return p


def _resample(p: NDArray[np.float64], m: int) -> NDArray[np.float64]:
    """`m` points uniform in arc length along closed polyline `p` (n, 2), starting at p[0]."""
    closed = np.vstack([p, p[:1]])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    s = np.arange(m) * (arc[-1] / m)
    return np.stack([np.interp(s, arc, closed[:, 0]), np.interp(s, arc, closed[:, 1])], axis=1)


def implicit(
    f: Callable | str,
    *,
    bounds: ArrayLike = ARENA_BOUNDS,
    resolution: int = DEFAULT_RESOLUTION,
    name: str = "implicit",
    spacing: float | None = None,
    speed_profile: SpeedProfile = None,
    spec: dict[str, Any] | None = None,
) -> ImplicitCurve:
    """Closed curve f(x, y) = 0 traced inside `bounds` (xmin, ymin, xmax, ymax) [m].

    `f` is a callable f(x, y) (vectorized or not) or an expression string (see `expr`). The zero
    level set is traced on a grid of `resolution` cells along the longer side, must be exactly one
    closed component, and is refined onto f = 0 by Newton steps; travel is counter-clockwise,
    starting at the rightmost point.
    """
    if isinstance(f, str):
        f = compile_expression(f, where=f"{name}: expression")
    elif not callable(f):
        raise CurveError(
            f"{name}: f must be a callable or an expression string, got {type(f).__name__}"
        )
    box = _bounds(bounds, name)
    if (
        isinstance(resolution, bool)
        or not isinstance(resolution, (int, np.integer))
        or not 16 <= resolution <= 2000
    ):
        raise CurveError(
            f"{name}: resolution must be an integer in [16, 2000], got {shown(resolution)}"
        )
    xmin, ymin, xmax, ymax = box
    cell = max(xmax - xmin, ymax - ymin) / resolution
    xs = np.linspace(xmin, xmax, max(2, round((xmax - xmin) / cell)) + 1)
    ys = np.linspace(ymin, ymax, max(2, round((ymax - ymin) / cell)) + 1)
    work = getattr(f, "operations", 0) * xs.size * ys.size
    if work > MAX_GRID_WORK:
        raise CurveError(
            f"{name}: resolution {resolution} gives {xs.size * ys.size} grid points, times "
            f"{f.operations} operations of the expression: more than {MAX_GRID_WORK:.3g}; "
            "lower the resolution or simplify the expression"
        )
    gx, gy = np.meshgrid(xs, ys)
    z = _call(f, gx, gy)  # (ny, nx)
    bad = ~np.isfinite(z)
    if bad.any():
        j, i = np.unravel_index(int(np.argmax(bad)), z.shape)
        raise CurveError(f"{name}: f is not finite at ({xs[i]:.4g}, {ys[j]:.4g}) inside the bounds")
    lines = contourpy.contour_generator(xs, ys, z, line_type=contourpy.LineType.Separate).lines(0.0)
    if len(lines) != 1:
        raise CurveError(
            f"{name}: f = 0 must be exactly one closed curve inside bounds {list(box)}, "
            f"found {len(lines)} pieces"
        )
    p = np.asarray(lines[0], dtype=np.float64)
    if len(p) < 4 or not np.allclose(p[0], p[-1]):
        raise CurveError(
            f"{name}: f = 0 is not closed inside bounds {list(box)} (it reaches the edge)"
        )
    p = p[:-1]
    step = 1e-6 * max(cell, 1e-6)
    p = _newton(f, p, step, name)
    area = 0.5 * float(np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1]))
    if area < 0:
        p = p[::-1]
    p = np.roll(p, -int(np.argmax(p[:, 0])), axis=0)
    for _ in range(2):
        length = float(np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1).sum())
        h = min(MAX_STEP, math.sqrt(8.0 * SAGITTA * _min_radius(p)))
        m = max(64, min(MAX_SAMPLES, math.ceil(length / h)))
        p = _newton(f, _resample(p, m), step, name)
    return ImplicitCurve(p, f, name=name, spacing=spacing, speed_profile=speed_profile, spec=spec)


def _min_radius(p: NDArray[np.float64]) -> float:
    """Smallest Menger-like curvature radius [m] along closed polyline `p` (n, 2)."""
    d = np.roll(p, -1, axis=0) - p
    ell = np.linalg.norm(d, axis=1)
    keep = ell > 0  # contour points on grid nodes can repeat
    d, ell = d[keep], ell[keep]
    prev, prev_ell = np.roll(d, 1, axis=0), np.roll(ell, 1)
    turn = np.abs(np.arctan2(prev[:, 0] * d[:, 1] - prev[:, 1] * d[:, 0], (prev * d).sum(axis=1)))
    k = float(np.max(turn / (0.5 * (ell + prev_ell))))
    return 1.0 / max(k, 1e-12)


def _bounds(bounds: Any, name: str) -> tuple[float, float, float, float]:
    if isinstance(bounds, (str, bytes, dict)) or not hasattr(bounds, "__len__") or len(bounds) != 4:
        raise CurveError(f"{name}: bounds must be [xmin, ymin, xmax, ymax], got {shown(bounds)}")
    vals = []
    for c in bounds:
        x = real(c, f"{name}: bounds entry")
        if abs(x) > 1e6:
            raise CurveError(f"{name}: bounds entry {shown(c)} exceeds 1e6 m")
        vals.append(x)
    xmin, ymin, xmax, ymax = vals
    if not (xmin < xmax and ymin < ymax):
        raise CurveError(f"{name}: bounds must have xmin < xmax and ymin < ymax, got {vals}")
    return xmin, ymin, xmax, ymax
