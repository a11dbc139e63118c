"""Curve: a closed curve sampled as a closed polyline, with arc length and fast projection.

Every curve kind (polyline, B-spline, parametric, implicit, built-ins) reduces to this one class:
M vertices in travel order, exactly the user's points for polylines, and within about 1e-7 m of
the true curve for smooth kinds. Between vertices, points are on the segments; tangents and
curvatures are interpolated linearly in arc length from their vertex values.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from curve_env.curves import validate
from curve_env.curves.validate import MAX_VERTICES, CurveError

SpeedProfile = str | list | Callable[[NDArray[np.float64]], ArrayLike] | None
"""None, "density", [[u [m], scale], ...] knots (periodic, piecewise linear) or a callable s(u)"""

_WINDOW = 6
"""half-width of the hinted projection's segment window [segments]"""
_WINDOW_ROUNDS = 3
"""re-centrings of the window before a hinted point falls back to the global search"""
_LOCATE_WALK = 8
"""segments walked from the u / L guess before bisecting (arc-length lookups)"""
_BOX = 16
"""consecutive vertices per bounding box of the global search [vertices]"""


@dataclass(frozen=True)
class Projection:
    """Closest points on a curve for n query points."""

    u: NDArray[np.float64]
    """(n,) arc length of the closest point [m], in [0, L)"""
    point: NDArray[np.float64]
    """(n, 2) closest point [m]"""
    distance: NDArray[np.float64]
    """(n,) signed distance [m], > 0 outside the enclosed region"""
    tangent: NDArray[np.float64]
    """(n, 2) unit tangent at the closest point, direction of travel"""


class Curve:
    """A closed curve given by its vertices (M, 2) [m] in travel order.

    Arguments:
        vertices: (M, 2) closed polyline [m], last vertex not repeated.
        name: label used in messages and specs.
        spacing: desired gap u_d between robots along the curve [m], or None.
        speed_profile: None, "density" (slower where vertices are denser), [[u, scale], ...]
            knots, or a callable s(u) > 0 of arc length u [m].
        spec: JSON-able spec that rebuilds this curve (ignored by `to_spec` if it does not
            serialise).
    """

    def __init__(
        self,
        vertices: ArrayLike,
        *,
        name: str = "curve",
        spacing: float | None = None,
        speed_profile: SpeedProfile = None,
        spec: dict[str, Any] | None = None,
    ) -> None:
        if hasattr(vertices, "__len__"):
            validate.check_count(len(vertices), f"{name}: points")
        v = np.array(vertices, dtype=np.float64)  # (M, 2)
        validate.check_closed_polyline(v, where=f"{name}: points")
        if spacing is not None and validate.real(spacing, f"{name}: spacing") <= 0:
            shown = validate.shown(spacing)
            raise CurveError(f"{name}: spacing must be a positive number of metres, got {shown}")
        v.setflags(write=False)
        self.name = str(name)
        self.vertices = v
        self.spacing = None if spacing is None else float(spacing)
        m = len(v)
        self._m = m
        seg = np.roll(v, -1, axis=0) - v  # (M, 2)
        self._seg = seg
        self._seglen = np.hypot(seg[:, 0], seg[:, 1])  # (M,)
        self.arc = np.concatenate([[0.0], np.cumsum(self._seglen)])  # (M + 1,)
        self.arc.setflags(write=False)
        self.length = float(self.arc[-1])
        self._h_max = float(self._seglen.max())
        # Components for the vectorized segment distances.
        self._vx, self._vy = v[:, 0].copy(), v[:, 1].copy()
        self._sx, self._sy = seg[:, 0].copy(), seg[:, 1].copy()
        self._inv_len2 = 1.0 / self._seglen**2
        d = seg / self._seglen[:, None]  # (M, 2) unit segment directions
        self._dir = d
        prev = np.roll(d, 1, axis=0)
        bis = prev + d
        self._vtan = bis / np.linalg.norm(bis, axis=1)[:, None]  # (M, 2) vertex tangents
        turn = np.arctan2(prev[:, 0] * d[:, 1] - prev[:, 1] * d[:, 0], (prev * d).sum(axis=1))
        self._vcurv = turn / (0.5 * (self._seglen + np.roll(self._seglen, 1)))  # (M,) [1/m]
        area = 0.5 * float(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))
        self.orientation = 1 if area > 0 else -1
        self.area = abs(area)
        kmax = float(np.abs(self._vcurv).max())
        self.min_radius = math.inf if kmax == 0.0 else 1.0 / kmax
        lo, hi = v.min(axis=0), v.max(axis=0)
        self.bounds = (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
        self._profile_u: NDArray[np.float64] | None = None
        self._profile_s: NDArray[np.float64] | None = None
        self._profile_fn: Callable | None = None
        self._set_profile(speed_profile)
        self._spec = None if spec is None else dict(spec)
        self._rank: NDArray[np.int64] | None = None
        self._track_args: tuple | None = None
        """`track_args()` (built at its first call)"""
        self._points_args: tuple | None = None
        """`points_args()` (built at its first call)"""
        starts = np.arange(0, m, _BOX)
        self._boxes = np.stack([np.minimum.reduceat(v[:, 0], starts),
                                np.minimum.reduceat(v[:, 1], starts),
                                np.maximum.reduceat(v[:, 0], starts),
                                np.maximum.reduceat(v[:, 1], starts)], axis=1)
        """(ceil(M / _BOX), 4) each run of vertices' bounds x0, y0, x1, y1 [m] (global search)"""

    def __repr__(self) -> str:
        return f"Curve({self.name!r}, M={len(self.vertices)}, L={self.length:.6g} m)"

    # ---------------------------------------------------------------- speed profile
    def _set_profile(self, profile: SpeedProfile) -> None:
        if profile is None:
            return
        if isinstance(profile, str):
            if profile != "density":
                raise CurveError(
                    f"{self.name}: speed_profile must be 'density', a list of [u, scale] knots "
                    f"or a callable, got {validate.shown(profile)}"
                )
            local = 0.5 * (self._seglen + np.roll(self._seglen, 1))  # (M,) [m]
            self._profile_u = self.arc[:-1].copy()
            self._profile_s = local / self._seglen.mean()
            return
        if callable(profile):
            s = np.broadcast_to(
                np.asarray(profile(self.arc[:-1].copy()), dtype=np.float64), (self._m,)
            )
            _check_scale(s, f"{self.name}: speed_profile")
            self._profile_fn = profile
            return
        knots = validate.as_points(profile, f"{self.name}: speed_profile", min_count=1)
        u, s = knots[:, 0], knots[:, 1]
        if (u < 0).any() or (u >= self.length).any():
            i = int(np.argmax((u < 0) | (u >= self.length)))
            raise CurveError(
                f"{self.name}: speed_profile[{i}]: u={u[i]:g} m is outside [0, L={self.length:.6g})"
            )
        if (np.diff(u) <= 0).any():
            i = int(np.argmax(np.diff(u) <= 0)) + 1
            raise CurveError(f"{self.name}: speed_profile[{i}]: knots must increase strictly in u")
        _check_scale(s, f"{self.name}: speed_profile")
        self._profile_u, self._profile_s = u, s

    def _profile_knots(self) -> list[list[float]] | None:
        """The profile as JSON knots [[u, s], ...] (callables sampled at the vertices)."""
        if self._profile_fn is not None:
            u = self.arc[:-1]
            return np.stack([u, self.speed_scale(u)], axis=1).tolist()
        if self._profile_u is None:
            return None
        return np.stack([self._profile_u, self._profile_s], axis=1).tolist()

    # ---------------------------------------------------------------- evaluation
    def _locate(self, u: ArrayLike) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
        """Segment index and fraction along it for arc lengths `u` (...,) [m]."""
        u = np.mod(np.asarray(u, dtype=np.float64), self.length)
        i = np.clip(np.searchsorted(self.arc, u, side="right") - 1, 0, self._m - 1)
        return i, (u - self.arc[i]) / self._seglen[i]

    def point(self, u: ArrayLike) -> NDArray[np.float64]:
        """Point at arc length `u` (...,) [m] mod L -> (..., 2) [m]."""
        i, f = self._locate(u)
        return self.vertices[i] + f[..., None] * self._seg[i]

    def tangent(self, u: ArrayLike) -> NDArray[np.float64]:
        """Unit tangent (direction of travel) at `u` (...,) [m] -> (..., 2)."""
        return self._tangent_at(*self._locate(u))

    def _tangent_at(self, i: NDArray[np.intp], f: NDArray[np.float64]) -> NDArray[np.float64]:
        """Unit tangent (..., 2) at fraction `f` along segments `i` (...,)."""
        t = (1.0 - f)[..., None] * self._vtan[i] + f[..., None] * self._vtan[(i + 1) % self._m]
        return t / np.linalg.norm(t, axis=-1, keepdims=True)

    def normal(self, u: ArrayLike) -> NDArray[np.float64]:
        """Unit normal at `u` (...,) [m]: the tangent rotated +90 deg (to the left) -> (..., 2)."""
        t = self.tangent(u)
        return np.stack([-t[..., 1], t[..., 0]], axis=-1)

    def curvature(self, u: ArrayLike) -> NDArray[np.float64]:
        """Signed curvature at `u` (...,) [m] -> (...,) [1/m], > 0 turning left."""
        i, f = self._locate(u)
        return (1.0 - f) * self._vcurv[i] + f * self._vcurv[(i + 1) % self._m]

    def curvature_and_points(
        self, u: ArrayLike, ds: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """`curvature(u)` (n,) [1/m] and `point(u[:, None] + ds[None, :])` (n, P, 2) [m] for
        arc lengths `u` (n,) and offsets `ds` (P,) [m], in one pass."""
        u = np.ascontiguousarray(u, dtype=np.float64).reshape(-1)
        ds = np.ascontiguousarray(ds, dtype=np.float64).reshape(-1)
        curv, pts = np.empty(u.shape[0]), np.empty((u.shape[0], ds.shape[0], 2))
        curvature_points(u, ds, *self.points_args(), curv, pts)
        return curv, pts

    def points_args(self) -> tuple:
        """The curve's own arrays `curvature_points` takes after `u` and `ds` (arc, seglen,
        vcurv, vx, vy, sx, sy, length), gathered once."""
        if self._points_args is None:
            self._points_args = (self.arc, self._seglen, self._vcurv, self._vx, self._vy,
                                 self._sx, self._sy, self.length)
        return self._points_args

    @property
    def profiled(self) -> bool:
        """Whether the curve has a speed profile (without one `speed_scale` is all ones)."""
        return self._profile_fn is not None or self._profile_u is not None

    def speed_scale(self, u: ArrayLike) -> NDArray[np.float64]:
        """Speed profile s(u) > 0 at `u` (...,) [m] -> (...,); all ones without a profile."""
        u = np.asarray(u, dtype=np.float64)
        if not self.profiled:
            return np.ones_like(u)
        u = np.mod(u, self.length)
        if self._profile_fn is not None:
            return np.broadcast_to(
                np.asarray(self._profile_fn(u), dtype=np.float64), u.shape
            ).copy()
        return np.interp(u, self._profile_u, self._profile_s, period=self.length)

    def ahead(self, u: ArrayLike, ds: ArrayLike) -> NDArray[np.float64]:
        """Point at arc length u + ds (wrapping at L), for `u`, `ds` (...,) [m] -> (..., 2) [m]."""
        return self.point(np.asarray(u, dtype=np.float64) + np.asarray(ds, dtype=np.float64))

    def arc_gap(self, u_i: ArrayLike, u_j: ArrayLike) -> NDArray[np.float64]:
        """Signed gap from u_i to u_j along travel (...,) [m], in [-L/2, L/2)."""
        half = 0.5 * self.length
        diff = np.asarray(u_j, dtype=np.float64) - np.asarray(u_i, dtype=np.float64)
        gap = np.mod(diff + half, self.length) - half
        return np.where(gap >= half, gap - self.length, gap)  # mod can round up to L

    # ---------------------------------------------------------------- projection
    def project(self, points: ArrayLike, hint: ArrayLike | None = None) -> Projection:
        """Closest point on the curve for each of `points` (n, 2) [m].

        `hint` holds each point's previous arc length u* (n,) [m]; with it the search is local
        (a Newton step along the tangent, then a window of segments around it; cost independent of
        M), falling back to the global search only where the window cannot contain the minimum.
        Without it the search is global and exact; ties go to the smallest u.
        """
        p = np.asarray(points, dtype=np.float64)
        if p.ndim == 1:
            p = p.reshape(1, -1)
        if p.ndim != 2 or p.shape[1] != 2:
            raise ValueError(f"points must have shape (n, 2), got {np.shape(points)}")
        if not np.isfinite(p).all():
            raise ValueError("points must be finite")
        if len(p) == 0:
            return self._projection(p, np.zeros(0, dtype=np.intp), np.zeros(0))
        if hint is None or not self.trackable:
            seg, t = self._project_global(p)
        else:
            h = np.asarray(hint, dtype=np.float64).reshape(-1)
            if h.shape != (len(p),) or not np.isfinite(h).all():
                raise ValueError(
                    f"hint must be finite with shape ({len(p)},), got {np.shape(hint)}"
                )
            seg, t = self._project_local(p, h)
        return self._projection(p, seg, t)

    def track(self, points: NDArray[np.float64], hint: NDArray[np.float64]
              ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """`project(points, hint)` as arrays (u (n,), distance (n,), point (n, 2), tangent
        (n, 2)) in one compiled pass, for `points` (n, 2) [m] and `hint` (n,) [m] float64
        arrays (the env's hot path; other input raises `ValueError` as in `project`)."""
        if not (isinstance(points, np.ndarray) and isinstance(hint, np.ndarray)
                and points.dtype == np.float64 and hint.dtype == np.float64
                and points.ndim == 2 and points.shape[1] == 2 and hint.shape == points.shape[:1]
                and self.trackable):
            p = self.project(points, hint)  # its checks name the problem
            return p.u, p.distance, p.point, p.tangent
        n = points.shape[0]  # the outputs made here: a kernel's own arrays cost boxing
        u, q, dist, tangent = np.empty(n), np.empty((n, 2)), np.empty(n), np.empty((n, 2))
        if not _track(points, hint, u, q, dist, tangent, *self.track_args()):
            p = self.project(points, hint)  # raises, naming the problem
        return u, dist, q, tangent

    @property
    def trackable(self) -> bool:
        """Whether `track` (`_track`) follows hints here; a curve of too few vertices for its
        search window is always projected globally."""
        return self._m > 2 * _WINDOW + 1

    def track_args(self) -> tuple:
        """The curve's own arrays `_track` takes after the points, hints and outputs:
        `points_args()`, then inv_len2, direc, vtan, orientation, rank, boxes and h_max,
        gathered once (read only when `trackable`)."""
        if self._track_args is None:
            self._track_args = (*self.points_args(), self._inv_len2, self._dir, self._vtan,
                                float(self.orientation), self._tree_rank(), self._boxes,
                                self._h_max)
        return self._track_args

    def _segment_distance(
        self, p: NDArray[np.float64], seg: NDArray[np.intp]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Fraction t in [0, 1] of the closest point on segments `seg` (...,) to `p` (..., 2),
        and the squared distance (...,) [m^2]."""
        px, py = p[..., 0], p[..., 1]
        ax, ay = self._vx[seg], self._vy[seg]
        bx, by = self._sx[seg], self._sy[seg]
        t = np.minimum(
            np.maximum(((px - ax) * bx + (py - ay) * by) * self._inv_len2[seg], 0.0), 1.0
        )
        dx, dy = px - ax - t * bx, py - ay - t * by
        return t, dx * dx + dy * dy

    def _project_global(
        self, p: NDArray[np.float64]
    ) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
        return _global_search(p, self._vx, self._vy, self._sx, self._sy, self._inv_len2,
                              self.arc, self._seglen, self._tree_rank(), self._boxes, self._h_max,
                              self.length)

    def _tree_rank(self) -> NDArray[np.int64]:
        """(M,) each vertex's place in a k-d tree's leaf order (scipy's `cKDTree` of the
        vertices): the order in which the global search meets candidates, which decides
        between candidates at the same u (a vertex reached from both of its segments)."""
        if self._rank is None:
            rank = np.empty(self._m, dtype=np.int64)
            rank[cKDTree(self.vertices).indices] = np.arange(self._m)
            self._rank = rank
        return self._rank

    def _project_local(
        self, p: NDArray[np.float64], hint: NDArray[np.float64]
    ) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
        seg, t, lost = _local_search(p, hint, self.arc, self._vx, self._vy, self._sx, self._sy,
                                     self._seglen, self._inv_len2, self._vtan, self.length)
        if lost.any():
            seg[lost], t[lost] = self._project_global(p[lost])
        return seg, t

    def _projection(
        self, p: NDArray[np.float64], seg: NDArray[np.intp], t: NDArray[np.float64]
    ) -> Projection:
        u, q, dist, tangent = _closest(p, seg.astype(np.intp), t, self.arc, self._vx, self._vy,
                                       self._sx, self._sy, self._seglen, self._dir, self._vtan,
                                       self.length, float(self.orientation))
        return Projection(u=u, point=q, distance=dist, tangent=tangent)

    # ---------------------------------------------------------------- derived curves, specs
    def resample(self, m: int) -> Curve:
        """A polyline of `m` vertices uniform in arc length (the paper uses 400); keeps the
        speed profile and spacing.

        With m >= M the current vertices are kept (so a polygon keeps its corners and its
        length) and each segment gets a share of the new vertices proportional to its length.
        """
        integer = isinstance(m, (int, np.integer)) and not isinstance(m, bool)
        if not integer or not 3 <= m <= MAX_VERTICES:
            raise ValueError(
                f"m must be an integer in [3, {MAX_VERTICES}], got {validate.shown(m)}"
            )
        if m < self._m:
            u = np.arange(m) * (self.length / m)
        else:
            share = self._seglen * ((m - self._m) / self.length)  # (M,) extra vertices, real
            extra = np.floor(share).astype(np.intp)
            left = (m - self._m) - int(extra.sum())
            extra[np.argsort(extra - share, kind="stable")[:left]] += 1  # largest remainders
            per = extra + 1
            first = np.repeat(self.arc[:-1], per)
            k = np.arange(m) - np.repeat(np.cumsum(per) - per, per)
            u = first + k * np.repeat(self._seglen / per, per)
        out = Curve(self.point(u), name=self.name, spacing=self.spacing)
        ratio = self.length / out.length
        if self._profile_fn is not None:
            fn = self._profile_fn
            out._profile_fn = lambda s: fn(np.asarray(s) * ratio)
        elif self._profile_u is not None:
            out._profile_u = np.minimum(self._profile_u / ratio, np.nextafter(out.length, 0))
            out._profile_s = self._profile_s.copy()
        return out

    def to_spec(self) -> dict[str, Any]:
        """JSON-able spec; `load(to_spec())` rebuilds the same curve.

        The original spec when there is one, else the vertices as a polyline plus the profile.
        """
        if self._spec is not None:
            try:
                return json.loads(json.dumps(self._spec, allow_nan=False))
            except (TypeError, ValueError):
                pass  # e.g. a callable speed profile: describe the curve by its vertices instead
        spec: dict[str, Any] = {
            "type": "polyline",
            "name": self.name,
            "points": self.vertices.tolist(),
        }
        if self.spacing is not None:
            spec["spacing"] = self.spacing
        knots = self._profile_knots()
        if knots is not None:
            spec["speed_profile"] = knots
        return spec

    def check_for_robots(
        self, arena: tuple[float, float] = (2.0, 1.5), robot_radius: float = 0.035
    ) -> None:
        """Raise `CurveError` (a ValueError) unless robots of `robot_radius` [m] can track this
        curve in `arena` (width, height) [m]: inside with a one-radius margin, curvature radius
        >= robot radius, no parts closer than a robot diameter."""
        validate.check_for_robots(self, arena, robot_radius)


def _check_scale(s: NDArray[np.float64], where: str) -> None:
    bad = ~(np.isfinite(s) & (s > 0))
    if bad.any():
        i = int(np.argmax(bad))
        raise CurveError(f"{where}: scale {s[i]!r} at knot {i} must be finite and > 0")


# ------------------------------------------------------------------ compiled projection kernels
# Scalar forms of `Curve._locate`, `_tangent_at` and `_segment_distance`, operation for
# operation (same rounding), fused so that a hinted projection of n points is one call.


@numba.njit(cache=True, inline="always")
def _locate_one(u, arc, seglen, length):  # pragma: no cover
    """Segment and fraction of arc length u: the last vertex with arc <= u (searchsorted side
    right), found by walking from the guess u / L * M (exact for arc-length-uniform curves) and
    by bisection when that is more than `_LOCATE_WALK` segments off: the same index either way."""
    if not 0.0 < u < length:  # inside (0, L), u % L is u itself, bit for bit: skip the fmod
        u = u % length
    m = seglen.shape[0]
    i = min(max(int(u * (m / length)), 0), m)
    found = False
    for _ in range(_LOCATE_WALK):
        if arc[i] > u:
            i -= 1
        elif i < m and arc[i + 1] <= u:
            i += 1
        else:
            found = True
            break
    if not found:
        i = np.searchsorted(arc, u, side="right") - 1
    i = min(max(i, 0), m - 1)
    return i, (u - arc[i]) / seglen[i]


@numba.njit(cache=True, inline="always")
def _tangent_one(i, f, vtan):  # pragma: no cover
    j = i + 1 if i + 1 < vtan.shape[0] else 0
    tx = (1.0 - f) * vtan[i, 0] + f * vtan[j, 0]
    ty = (1.0 - f) * vtan[i, 1] + f * vtan[j, 1]
    norm = math.sqrt(tx * tx + ty * ty)
    return tx / norm, ty / norm


@numba.njit(cache=True)
def _local_search(p, hint, arc, vx, vy, sx, sy, seglen, inv_len2, vtan, length):  # pragma: no cover
    """Segment and fraction (n,) of the closest point in a window around each hint; `lost` (n,)
    marks points whose minimum stayed on the window's edge for all rounds (`_window_into`)."""
    n = p.shape[0]
    seg = np.empty(n, dtype=np.intp)
    frac = np.empty(n)
    lost = np.zeros(n, dtype=np.bool_)
    _window_into(p, hint, arc, vx, vy, sx, sy, seglen, inv_len2, vtan, length, seg, frac, lost)
    return seg, frac, lost


@numba.njit(cache=True, inline="always")
def _segment_one(px, py, s, vx, vy, sx, sy, inv_len2):  # pragma: no cover
    """Fraction t in [0, 1] of the closest point of segment s to (px, py), squared distance."""
    ax, ay, bx, by = vx[s], vy[s], sx[s], sy[s]
    t = min(max(((px - ax) * bx + (py - ay) * by) * inv_len2[s], 0.0), 1.0)
    dx, dy = px - ax - t * bx, py - ay - t * by
    return t, dx * dx + dy * dy


@numba.njit(cache=True)
def _window_into(p, hint, arc, vx, vy, sx, sy, seglen, inv_len2, vtan, length, seg, frac,
                 lost):  # pragma: no cover
    """`_local_search` into `seg`, `frac`, `lost` (n,): each point's segment and fraction in a
    window of 2 `_WINDOW` + 1 segments, re-centred on its best segment up to `_WINDOW_ROUNDS`
    times while that is on the window's edge (then `lost`).

    The window is centred by a Newton step from the hint: the point's tangential offset t from
    the hinted curve point, divided by 1 - kappa * n (kappa: mean signed curvature over
    u* +- |t|, n: the point's offset along the left normal), the arc-length change of the closest
    point to first order; the divisor is kept >= 0.2 near the centre of curvature. Without the
    curvature factor a robot 0.5 m outside a 0.5 m circle lands |t| * 0.55 off, tens of
    segments on a 40,000-point curve.

    Loops over the points (the window centres, into `seg`; then the windows) with no call per
    point that takes the curve's arrays: such a call costs an atomic reference count per array
    in and out, which was most of its time."""
    m = seglen.shape[0]
    for r in range(p.shape[0]):
        px, py, h = p[r, 0], p[r, 1], hint[r]
        i, f = _locate_one(h, arc, seglen, length)
        tx, ty = _tangent_one(i, f, vtan)
        qx, qy = vx[i] + f * sx[i], vy[i] + f * sy[i]
        along = (px - qx) * tx + (py - qy) * ty
        normal_offset = (py - qy) * tx - (px - qx) * ty
        # mean curvature over +-|along| (fine polylines lump their turn into few vertices)
        half = max(abs(along), seglen[i])
        ia, fa = _locate_one(h - half, arc, seglen, length)
        ib, fb = _locate_one(h + half, arc, seglen, length)
        ax, ay = _tangent_one(ia, fa, vtan)
        bx, by = _tangent_one(ib, fb, vtan)
        kappa = math.atan2(ax * by - ay * bx, ax * bx + ay * by) / (2.0 * half)
        step = along / max(1.0 - kappa * normal_offset, 0.2)
        seg[r], _ = _locate_one(h + step, arc, seglen, length)
    # the windows in a loop of their own: no libm call (atan2 above) between their loads
    for r in range(p.shape[0]):
        px, py, centre = p[r, 0], p[r, 1], seg[r]
        best_s, best_t = 0, 0.0
        inside = False
        for _round in range(_WINDOW_ROUNDS):
            best_k, best_d2 = 0, 0.0
            first = centre - _WINDOW
            wraps = first < 0 or first + 2 * _WINDOW >= m  # else segments first .. first + 2 W
            for k in range(2 * _WINDOW + 1):
                s = first + k
                if wraps:
                    if s < 0:
                        s += m
                    elif s >= m:
                        s -= m
                # an unsigned index: 0 <= s < m, no negative-index wrap on each of its loads
                t, d2 = _segment_one(px, py, np.uint64(s), vx, vy, sx, sy, inv_len2)
                if k == 0 or d2 < best_d2:
                    best_k, best_d2, best_s, best_t = k, d2, s, t
            centre = best_s
            if best_k != 0 and best_k != 2 * _WINDOW:
                inside = True
                break
        seg[r], frac[r], lost[r] = best_s, best_t, not inside


@numba.njit(cache=True)
def _closest(p, seg, frac, arc, vx, vy, sx, sy, seglen, direc, vtan, length,
             orientation):  # pragma: no cover
    """Arc length u (n,), point (n, 2), signed distance (n,) and tangent (n, 2) of the points
    at fraction `frac` along segments `seg` (see `Curve._projection`)."""
    n = p.shape[0]
    u = np.empty(n)
    q = np.empty((n, 2))
    dist = np.empty(n)
    tangent = np.empty((n, 2))
    for r in range(n):
        u[r], q[r, 0], q[r, 1], dist[r], tangent[r, 0], tangent[r, 1] = _closest_one(
            p[r, 0], p[r, 1], seg[r], frac[r], arc, vx, vy, sx, sy, seglen, direc, vtan, length,
            orientation)
    return u, q, dist, tangent


@numba.njit(cache=True, inline="always")
def _closest_one(px, py, s, t, arc, vx, vy, sx, sy, seglen, direc, vtan, length,
                 orientation):  # pragma: no cover
    """`_closest` for one point: (u, point x, point y, signed distance, tangent x, tangent y)."""
    m = seglen.shape[0]
    qx, qy = vx[s] + t * sx[s], vy[s] + t * sy[s]
    u = arc[s] + t * seglen[s]
    if not u < length:  # u >= 0; only u >= L changes under % L
        u = u % length
    dx, dy = px - qx, py - qy
    d = math.hypot(dx, dy)
    # side: the segment's left normal inside it; at a vertex the bisector pseudo-normal
    if t <= 0.0 or t >= 1.0:
        v = (s + 1) % m if t >= 1.0 else s
        side = vtan[v, 0] * dy - vtan[v, 1] * dx
    else:
        side = direc[s, 0] * dy - direc[s, 1] * dx
    tx, ty = _tangent_one(s, t, vtan)
    return u, qx, qy, (-1.0 if side > 0 else 1.0) * orientation * d, tx, ty


@numba.njit(cache=True)
def curvature_points(u, ds, arc, seglen, vcurv, vx, vy, sx, sy, length, curv,
                     pts):  # pragma: no cover
    """`Curve.curvature(u)` and `Curve.point(u + ds)`, operation for operation, into `curv`
    (n,) and `pts` (n, P, 2) (the caller's: a kernel's own arrays cost boxing)."""
    n, p, m = u.shape[0], ds.shape[0], seglen.shape[0]
    for r in range(n):
        i, f = _locate_one(u[r], arc, seglen, length)
        j = i + 1 if i + 1 < m else 0
        curv[r] = (1.0 - f) * vcurv[i] + f * vcurv[j]
        for q in range(p):
            i, f = _locate_one(u[r] + ds[q], arc, seglen, length)
            pts[r, q, 0] = vx[i] + f * sx[i]
            pts[r, q, 1] = vy[i] + f * sy[i]


@numba.njit(cache=True)
def _track(p, hint, u, q, dist, tangent, arc, seglen, vcurv, vx, vy, sx, sy, length, inv_len2,
           direc, vtan, orientation, rank, boxes, h_max):  # pragma: no cover
    """`_local_search`, `_global_search` for the points it lost, then `_closest`, into u (n,),
    point `q` (n, 2), distance (n,), tangent (n, 2), with the curve's `Curve.track_args()`
    (`vcurv` is not read); returns whether it did: nothing is computed (False) if a point or
    hint is not finite."""
    n = p.shape[0]
    for r in range(n):
        if not (math.isfinite(p[r, 0]) and math.isfinite(p[r, 1]) and math.isfinite(hint[r])):
            return False
    seg = np.empty(n, dtype=np.intp)
    frac = np.empty(n)
    is_lost = np.empty(n, dtype=np.bool_)
    _window_into(p, hint, arc, vx, vy, sx, sy, seglen, inv_len2, vtan, length, seg, frac, is_lost)
    lost = np.empty(n, dtype=np.intp)
    n_lost = 0
    for r in range(n):
        if is_lost[r]:
            lost[n_lost] = r
            n_lost += 1
            continue
        u[r], q[r, 0], q[r, 1], dist[r], tangent[r, 0], tangent[r, 1] = _closest_one(
            p[r, 0], p[r, 1], seg[r], frac[r], arc, vx, vy, sx, sy, seglen, direc, vtan, length,
            orientation)
    if n_lost:
        where = lost[:n_lost]
        g_seg, g_frac = _global_search(p[where], vx, vy, sx, sy, inv_len2, arc, seglen, rank,
                                       boxes, h_max, length)
        for k in range(n_lost):
            r = where[k]
            u[r], q[r, 0], q[r, 1], dist[r], tangent[r, 0], tangent[r, 1] = _closest_one(
                p[r, 0], p[r, 1], g_seg[k], g_frac[k], arc, vx, vy, sx, sy, seglen, direc, vtan,
                length, orientation)
    return True


@numba.njit(cache=True)
def _global_search(p, vx, vy, sx, sy, inv_len2, arc, seglen, rank, boxes, h_max,
                   length):  # pragma: no cover
    """Segment and fraction (n,) of each point's closest point on the whole curve, exact.

    The best segment has an end within d* + h/2 <= d0 + h/2 of the point (d0: the nearest
    vertex, h: the longest segment), so the candidates are both segments of every vertex
    within that radius (with a relative 1e-12 to spare). Candidates within a relative 1e-9 of
    the smallest squared distance are ties and the smallest u among them wins; at equal u
    (a vertex, reached as the start of one segment and the end of the other) the first in the
    order of a k-d tree's ball query wins: every vertex's own segment before its predecessor's,
    each group in the tree's leaf order `rank` (M,). That is the result scipy's `cKDTree`
    nearest and ball queries gave this search, bit for bit.

    `boxes` (ceil(M / _BOX), 4) bound each run of `_BOX` vertices (x0, y0, x1, y1); a box
    whose squared distance from the point is above the bound in hand is skipped (no vertex in
    it is nearer: rounding is monotone, so the box's distance never exceeds a vertex's)."""
    n, m, nb = p.shape[0], vx.shape[0], boxes.shape[0]
    seg = np.empty(n, dtype=np.intp)
    frac = np.empty(n)
    box_d2 = np.empty(nb)
    cand_s = np.empty(2 * m, dtype=np.intp)
    cand_t = np.empty(2 * m)
    cand_d2 = np.empty(2 * m)
    cand_key = np.empty(2 * m, dtype=np.int64)
    for r in range(n):
        px, py = p[r, 0], p[r, 1]
        first = 0
        for b in range(nb):
            ex = max(boxes[b, 0] - px, 0.0, px - boxes[b, 2])
            ey = max(boxes[b, 1] - py, 0.0, py - boxes[b, 3])
            box_d2[b] = ex * ex + ey * ey
            if box_d2[b] < box_d2[first]:
                first = b
        d2_min = np.inf
        for q in range(nb + 1):
            b = first if q == 0 else q - 1
            if (q > 0 and b == first) or not box_d2[b] < d2_min:
                continue
            for i in range(b * _BOX, min(b * _BOX + _BOX, m)):
                dx, dy = px - vx[i], py - vy[i]
                d2 = dx * dx + dy * dy
                if d2 < d2_min:
                    d2_min = d2
        radius = math.sqrt(d2_min) * (1 + 1e-12) + 0.5 * h_max + 1e-12
        r2 = radius * radius
        k = 0
        best = np.inf
        for b in range(nb):
            if not box_d2[b] <= r2:
                continue
            for i in range(b * _BOX, min(b * _BOX + _BOX, m)):
                dx, dy = px - vx[i], py - vy[i]
                if not dx * dx + dy * dy <= r2:
                    continue
                for half in range(2):
                    s = i if half == 0 else (i - 1 if i > 0 else m - 1)
                    t, d2 = _segment_one(px, py, s, vx, vy, sx, sy, inv_len2)
                    cand_s[k], cand_t[k], cand_d2[k] = s, t, d2
                    cand_key[k] = half * m + rank[i]
                    k += 1
                    if d2 < best:
                        best = d2
        tie = best * (1 + 1e-9) + 1e-24
        win, win_u, win_key = -1, 0.0, 0
        for e in range(k):
            if not cand_d2[e] <= tie:
                continue
            u = (arc[cand_s[e]] + cand_t[e] * seglen[cand_s[e]]) % length
            if win < 0 or u < win_u or (u == win_u and cand_key[e] < win_key):
                win, win_u, win_key = e, u, cand_key[e]
        seg[r], frac[r] = cand_s[win], cand_t[win]
    return seg, frac
