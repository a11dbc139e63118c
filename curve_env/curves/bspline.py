"""Periodic B-splines: from control points, or interpolating through points."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import BSpline, make_interp_spline

from curve_env.curves.base import Curve, SpeedProfile
from curve_env.curves.parametric import sample
from curve_env.curves.validate import DUPLICATE_TOL, CurveError, as_points, shown


def bspline(
    control_points: ArrayLike | None = None,
    *,
    points: ArrayLike | None = None,
    degree: int = 3,
    name: str = "bspline",
    spacing: float | None = None,
    speed_profile: SpeedProfile = None,
    spec: dict[str, Any] | None = None,
) -> Curve:
    """Closed periodic B-spline of `degree` [1..5] from `control_points` (n, 2) [m], or through
    `points` (n, 2) [m] (chord-length parameter). Exactly one of the two must be given."""
    if (control_points is None) == (points is None):
        raise CurveError(f"{name}: give exactly one of 'control_points' or 'points'")
    if (
        isinstance(degree, bool)
        or not isinstance(degree, (int, np.integer))
        or not 1 <= degree <= 5
    ):
        raise CurveError(f"{name}: degree must be an integer in [1, 5], got {shown(degree)}")
    key = "control_points" if points is None else "points"
    where = f"{name}: {key}"
    pts = as_points(control_points if points is None else points, where, min_count=3)  # (n, 2)
    if len(pts) > 3 and np.array_equal(pts[0], pts[-1]):
        pts = pts[:-1]
    if len(pts) < degree + 1:
        raise CurveError(
            f"{where}: a degree-{degree} spline needs at least {degree + 1} points, got {len(pts)}"
        )
    gaps = np.linalg.norm(np.roll(pts, -1, axis=0) - pts, axis=1)
    if (gaps < DUPLICATE_TOL).any():
        i = int(np.argmax(gaps < DUPLICATE_TOL))
        raise CurveError(
            f"{where}[{i}] and [{(i + 1) % len(pts)}]: duplicate consecutive points "
            f"{pts[i].tolist()}"
        )
    n, k = len(pts), int(degree)
    if points is None:
        knots = np.arange(-k, n + k + 1, dtype=np.float64)
        spl = BSpline(knots, np.vstack([pts, pts[:k]]), k, extrapolate="periodic")
        scale = float(n)
    else:
        closed = np.vstack([pts, pts[:1]])
        x = np.concatenate([[0.0], np.cumsum(gaps)])
        try:
            spl = make_interp_spline(x, closed, k=k, bc_type="periodic")
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise CurveError(f"{where}: cannot interpolate a periodic spline: {exc}") from exc
        scale = float(x[-1])
    if spec is None:
        spec = {"type": "bspline", "name": name, key: pts.tolist()}
        if k != 3:
            spec["degree"] = k
        if spacing is not None:
            spec["spacing"] = spacing
        if speed_profile is not None and not callable(speed_profile):
            spec["speed_profile"] = speed_profile
    vertices = sample(lambda t: spl(np.asarray(t) * scale), name)
    return Curve(vertices, name=name, spacing=spacing, speed_profile=speed_profile, spec=spec)
