"""Curves from a callable g(t), t in [0, 1): sampled within about 1e-7 m, uniform in arc length."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from curve_env.curves.base import Curve, SpeedProfile
from curve_env.curves.validate import CurveError, check_coordinates

SAGITTA = 1e-7
"""largest gap between the sampled polyline and the true curve [m]"""
MAX_STEP = 1e-3
"""largest vertex spacing of a sampled smooth curve [m]"""
MAX_SAMPLES = 100_000
"""vertex cap for sampled smooth curves (below the cap of every curve, validate.MAX_VERTICES)"""
_DENSE = 8192
"""first-pass samples used to measure arc length and curvature"""


def evaluate(g: Callable, t: NDArray[np.float64], where: str) -> NDArray[np.float64]:
    """g at parameters `t` (N,) -> (N, 2) [m]; g may be vectorized or take one float at a time."""
    out = None
    try:
        with np.errstate(all="ignore"):
            out = np.asarray(g(t), dtype=np.float64)
    except Exception:  # noqa: BLE001 -- a scalar-only g fails on arrays in arbitrary ways; retried per point below
        out = None
    if out is not None and out.shape == (2, len(t)) and len(t) != 2:
        out = out.T
    if out is None or out.shape != (len(t), 2):
        try:
            with np.errstate(all="ignore"):
                out = np.array([np.asarray(g(float(ti)), dtype=np.float64).reshape(2) for ti in t])
        except Exception as exc:
            raise CurveError(f"{where}: g(t) failed or did not return (x, y): {exc}") from exc
    check_coordinates(out, f"{where}: g(t) at sample")
    return out


def sample(g: Callable, where: str) -> NDArray[np.float64]:
    """Vertices (M, 2) [m] of closed g(t), t in [0, 1), nearly uniform in arc length and within
    SAGITTA of the curve (spacing h with h^2 / (8 R_min) <= SAGITTA, h <= MAX_STEP)."""
    t0 = np.arange(_DENSE + 1) / _DENSE
    p = evaluate(g, t0, where)  # (N + 1, 2)
    extent = float(np.ptp(p, axis=0).max())
    if np.linalg.norm(p[-1] - p[0]) > 1e-7 * (1.0 + extent):
        raise CurveError(
            f"{where}: the curve is open: g(0) = {p[0].tolist()} but g(1) = {p[-1].tolist()}"
        )
    arc = _cumulative(p)
    length = float(arc[-1])
    if not length > 0:
        raise CurveError(f"{where}: the curve has zero length")
    h = min(MAX_STEP, math.sqrt(8.0 * SAGITTA / max(_max_curvature(p), 1e-12)))
    m = max(64, min(MAX_SAMPLES, math.ceil(length / h)))
    target = np.arange(m) * (length / m)
    t1 = np.interp(target, arc, t0)
    p1 = evaluate(g, t1, where)  # (M, 2)
    # Second pass: re-measure arc length on the finer points to even out the spacing.
    arc1 = _cumulative(np.vstack([p1, p[-1:]]))
    t2 = np.interp(target * (arc1[-1] / length), arc1, np.append(t1, 1.0))
    return evaluate(g, t2, where)


def _cumulative(p: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cumulative chord length (N,) [m] along open polyline `p` (N, 2)."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


def _max_curvature(p: NDArray[np.float64]) -> float:
    """Largest turning angle per length [1/m] along densely sampled closed `p` (N + 1, 2)."""
    d = np.diff(p, axis=0)
    ell = np.linalg.norm(d, axis=1)
    keep = ell > 1e-12 * ell.sum()
    d, ell = d[keep], ell[keep]
    prev, prev_ell = np.roll(d, 1, axis=0), np.roll(ell, 1)
    turn = np.abs(np.arctan2(prev[:, 0] * d[:, 1] - prev[:, 1] * d[:, 0], (prev * d).sum(axis=1)))
    return float(np.max(turn / (0.5 * (ell + prev_ell))))


def parametric(
    g: Callable,
    *,
    name: str = "parametric",
    spacing: float | None = None,
    speed_profile: SpeedProfile = None,
    spec: dict[str, Any] | None = None,
) -> Curve:
    """Closed curve x = g(t) [m], t in [0, 1), g(1) = g(0); travel in increasing t.

    `g` takes an array t (N,) and returns (N, 2) (or (2, N)), or takes one float and returns
    (x, y).
    """
    if not callable(g):
        raise CurveError(f"{name}: g must be callable, got {type(g).__name__}")
    return Curve(
        sample(g, name), name=name, spacing=spacing, speed_profile=speed_profile, spec=spec
    )
