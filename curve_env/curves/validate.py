"""Checks on curve input and geometry; every defect raises `CurveError` naming what and where."""

from __future__ import annotations

import math
import reprlib
from itertools import chain
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from curve_env.curves.sweep import first_crossing

if TYPE_CHECKING:
    from curve_env.curves.base import Curve

MAX_COORD = 1e6
"""largest accepted |coordinate| [m]"""
DUPLICATE_TOL = 1e-9
"""consecutive points closer than this are duplicates [m]"""
NEAR_TOUCH_ARC = 1.6
"""two curve parts closer than a robot diameter count as touching beyond this arc [diameters]"""
MAX_CHECK_SAMPLES = 1_000_000
"""upper bound on the near-touch resampling size"""
_CHUNK = 65_536
"""points per nearest-neighbour query of the near-touch check"""
MAX_VERTICES = 200_000
"""vertex cap of every curve (user points, sampled SVG paths, resampling, the env's
curve_resolution), checked before any array work"""
MAX_PAIRS = 200_000
"""candidate segment pairs the neighbour search of the self-intersection check may test (about
0.5 s, 15 MB); beyond, the sweep (0.2 to 0.4 s at MAX_VERTICES) is faster"""


class CurveError(ValueError):
    """A curve definition or file is invalid; the message names the defect and where it is."""


def shown(value: Any) -> str:
    """A short repr of user input for error messages (long lists and strings cut); a huge int
    by its size (its digits would flood the message, and beyond 4,300 digits Python refuses to
    print it)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**30:
        return f"an integer of {value.bit_length()} bits"
    try:
        return reprlib.repr(value)
    except ValueError:  # an int beyond Python's digit limit for str() inside a list
        return f"a {type(value).__name__} holding an integer too long to print"


def real(value: Any, where: str) -> float:
    """`value` as a finite float; bools, non-numbers, NaN, inf and ints beyond the float range
    raise `CurveError` naming `where`."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise CurveError(f"{where} must be a number, got {shown(value)}")
    try:
        x = float(value)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x):
        raise CurveError(f"{where} must be a finite number, got {shown(value)}")
    return x


def check_count(n: int, where: str, cap: int = MAX_VERTICES) -> None:
    """Reject `n` > `cap` points before anything is built from them."""
    if n > cap:
        raise CurveError(f"{where}: {n} points, more than the cap of {cap}")


def as_points(value: Any, where: str, min_count: int = 3) -> NDArray[np.float64]:
    """Parse `value` as (n, 2) finite coordinates [m], with MAX_VERTICES >= n >= `min_count`."""
    if isinstance(value, (list, tuple, np.ndarray)):
        check_count(len(value), where)
    arr = None
    if not isinstance(value, (str, bytes, dict)):
        try:
            arr = np.asarray(value)
        except (TypeError, ValueError):
            arr = None
    has_bool = False  # numpy would silently read JSON true/false as 1/0
    if isinstance(value, (list, tuple)):
        try:
            has_bool = bool in set(map(type, chain.from_iterable(value)))
        except TypeError:
            has_bool = True  # a row that is not a sequence: let the diagnosis name it
    if arr is None or has_bool or arr.dtype.kind not in "iuf" or arr.ndim != 2 or arr.shape[1] != 2:
        _diagnose_points(value, where)
        raise CurveError(f"{where}: expected a list of at least {min_count} [x, y] pairs")
    pts = arr.astype(np.float64)  # (n, 2)
    check_coordinates(pts, where)
    if len(pts) < min_count:
        raise CurveError(f"{where}: needs at least {min_count} points, got {len(pts)}")
    return pts


def _diagnose_points(value: Any, where: str) -> None:
    """Raise naming the first malformed entry of a would-be list of [x, y] pairs."""
    if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__len__"):
        raise CurveError(f"{where}: expected a list of [x, y] pairs, got {type(value).__name__}")
    for i, row in enumerate(value):
        if isinstance(row, (str, bytes, dict)) or not hasattr(row, "__len__") or len(row) != 2:
            raise CurveError(f"{where}[{i}]: expected an [x, y] pair, got {shown(row)}")
        for c in row:
            real(c, f"{where}[{i}]: coordinate")


def check_coordinates(pts: NDArray[np.float64], where: str) -> None:
    """Reject NaN, inf and |coordinate| > MAX_COORD in `pts` (n, 2)."""
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise CurveError(f"{where}[{i}]: non-finite coordinate {pts[i].tolist()}")
    huge = (np.abs(pts) > MAX_COORD).any(axis=1)
    if huge.any():
        i = int(np.argmax(huge))
        raise CurveError(f"{where}[{i}]: coordinate {pts[i].tolist()} exceeds {MAX_COORD:g} m")


def check_closed_polyline(v: NDArray[np.float64], where: str = "points") -> None:
    """Checks a closed polyline `v` (M, 2) [m] must pass to be a curve at all.

    Finite coordinates, >= 3 vertices, no duplicate consecutive vertices, no fold-back, non-zero
    area, no self-intersection.
    """
    if v.ndim != 2 or v.shape[1] != 2:
        raise CurveError(f"{where}: expected shape (M, 2), got {v.shape}")
    m = len(v)
    check_count(m, where)
    check_coordinates(v, where)
    if m < 3:
        raise CurveError(f"{where}: a closed curve needs at least 3 points, got {m}")
    seg = np.roll(v, -1, axis=0) - v  # (M, 2)
    seglen = np.hypot(seg[:, 0], seg[:, 1])  # (M,)
    dup = seglen < DUPLICATE_TOL
    if dup.any():
        i = int(np.argmax(dup))
        raise CurveError(
            f"{where}[{i}] and [{(i + 1) % m}]: duplicate consecutive points {v[i].tolist()}"
        )
    d = seg / seglen[:, None]
    prev = np.roll(d, 1, axis=0)
    cross = prev[:, 0] * d[:, 1] - prev[:, 1] * d[:, 0]
    dot = (prev * d).sum(axis=1)
    fold = (dot < 0) & (np.abs(cross) < 1e-12)
    if fold.any():
        i = int(np.argmax(fold))
        raise CurveError(f"{where}[{i}]: the curve folds back on itself at {v[i].tolist()}")
    _check_self_intersection(v, seg, seglen, where)
    length = float(seglen.sum())
    area = 0.5 * float(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))
    if abs(area) <= 1e-6 * length**2:
        raise CurveError(f"{where}: the curve encloses zero area ({area:.3g} m^2)")


def _check_self_intersection(
    v: NDArray[np.float64], seg: NDArray[np.float64], seglen: NDArray[np.float64], where: str
) -> None:
    """Exact segment-pair test on segments near each other (long segments split into pieces);
    when unevenly spaced vertices would make more than MAX_PAIRS candidate pairs, the sweep of
    `sweep.first_crossing` instead (the same answer in O(M log M) comparisons)."""
    m = len(v)
    piece = max(float(np.median(seglen)), float(seglen.sum()) / 2e5)
    n_pieces = np.ceil(seglen / piece).astype(np.intp)  # (M,)
    owner = np.repeat(np.arange(m), n_pieces)  # (P,) segment of each piece
    first = np.cumsum(n_pieces) - n_pieces
    frac = (np.arange(len(owner)) - first[owner] + 0.5) / n_pieces[owner]
    mid = v[owner] + frac[:, None] * seg[owner]  # (P, 2)
    r = piece * (1 + 1e-9)
    if _pair_bound(mid, r) > MAX_PAIRS:
        found = first_crossing(v)
        if found is not None:
            _raise_crossing(v, *found, where)
        return
    pairs = cKDTree(mid).query_pairs(r=r, output_type="ndarray")  # (K, 2)
    a, b = owner[pairs[:, 0]], owner[pairs[:, 1]]
    gap = np.abs(a - b)
    keep = (gap > 1) & (gap < m - 1)
    if not keep.any():
        return
    ab = np.unique(np.sort(np.stack([a[keep], b[keep]], axis=1), axis=1), axis=0)  # (K', 2)
    hit = segments_intersect(v[ab[:, 0]], v[(ab[:, 0] + 1) % m], v[ab[:, 1]], v[(ab[:, 1] + 1) % m])
    if hit.any():
        _raise_crossing(v, *ab[int(np.argmax(hit))], where)


def _pair_bound(mid: NDArray[np.float64], r: float) -> int:
    """Upper bound on the pairs of `mid` (P, 2) [m] closer than `r` [m]: pairs in neighbouring
    cells of an r-grid, counted in O(P log P) (a neighbour count would cost as much as listing
    the pairs). With r >= L / 2e5, the grid is at most about 1e5 cells wide."""
    cell = np.floor((mid - mid.min(axis=0)) / r).astype(np.int64) + 1  # (P, 2)
    width = int(cell[:, 1].max()) + 2
    keys, counts = np.unique(cell[:, 0] * width + cell[:, 1], return_counts=True)
    near = np.zeros(len(keys), dtype=np.int64)  # points in the 3 x 3 cells around each cell
    for step in (-width - 1, -width, -width + 1, -1, 0, 1, width - 1, width, width + 1):
        j = np.minimum(np.searchsorted(keys, keys + step), len(keys) - 1)
        near += np.where(keys[j] == keys + step, counts[j], 0)
    return int((counts * near).sum() - len(mid)) // 2


def _raise_crossing(v: NDArray[np.float64], i: int, j: int, where: str) -> None:
    raise CurveError(
        f"{where}: the curve intersects itself (segment {i} from {v[i].tolist()} crosses "
        f"segment {j} from {v[j].tolist()})"
    )


def segments_intersect(
    a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64], d: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """Whether segments [a, b] and [c, d] (all (K, 2)) share a point (touching counts)."""

    def orient(p: NDArray, q: NDArray, r: NDArray) -> NDArray:
        return np.sign(
            (q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (r[:, 0] - p[:, 0])
        )

    o1, o2 = orient(a, b, c), orient(a, b, d)
    o3, o4 = orient(c, d, a), orient(c, d, b)
    crossing = (o1 * o2 <= 0) & (o3 * o4 <= 0)
    collinear = (o1 == 0) & (o2 == 0)
    lo1, hi1 = np.minimum(a, b), np.maximum(a, b)
    lo2, hi2 = np.minimum(c, d), np.maximum(c, d)
    overlap = ((lo1 <= hi2) & (lo2 <= hi1)).all(axis=1)
    return np.where(collinear, overlap, crossing)


def check_for_robots(curve: Curve, arena: tuple[float, float], robot_radius: float) -> None:
    """Checks a curve must pass for robots of `robot_radius` [m] to track it in `arena` [m].

    Inside the arena with a margin of one robot radius, curvature radius >= robot radius, and no
    two parts of the curve closer than a robot diameter unless they are near along the curve.
    """
    r = real(robot_radius, "robot_radius")
    if r <= 0:
        raise CurveError(
            f"robot_radius must be a positive number of metres, got {shown(robot_radius)}"
        )
    if isinstance(arena, (str, bytes, dict)) or not hasattr(arena, "__len__") or len(arena) != 2:
        raise CurveError(f"arena must be (width, height) [m], got {shown(arena)}")
    width, height = (real(s, "arena") for s in arena)
    if not (width > 0 and height > 0):
        raise CurveError(f"arena must be (width, height) > 0 [m], got {shown(arena)}")
    xmin, ymin, xmax, ymax = curve.bounds
    for label, ok, value in (
        ("left", xmin >= r, xmin),
        ("bottom", ymin >= r, ymin),
        ("right", xmax <= width - r, xmax),
        ("top", ymax <= height - r, ymax),
    ):
        if not ok:
            raise CurveError(
                f"curve {curve.name!r} leaves the {width:g} x {height:g} m arena on the {label} "
                f"side (reaches {value:.4g} m, margin {r:g} m)"
            )
    if curve.min_radius < r:
        k = np.abs(curve.curvature(curve.arc[:-1]))
        i = int(np.argmax(k))
        raise CurveError(
            f"curve {curve.name!r}: curvature radius {curve.min_radius:.4g} m "
            f"at u={curve.arc[i]:.4g} m "
            f"{curve.vertices[i].tolist()} is below the robot radius {r:g} m"
        )
    diameter = 2.0 * r
    n = math.ceil(curve.length / (diameter / 4.0))
    if n > MAX_CHECK_SAMPLES:
        raise CurveError(
            f"curve {curve.name!r} is {curve.length:.4g} m long: too long to fit in the arena "
            f"without touching itself"
        )
    du = curve.length / n
    pts = curve.point(np.arange(n) * du)  # (n, 2)
    # Samples within NEAR_TOUCH_ARC * diameter along the ring are fewer than k - 1, so the k
    # nearest samples of each point hold its nearest far-along-the-ring sample if that is within
    # a diameter: O(n k) memory per chunk, however many parts of the curve crowd together.
    k = 2 * math.floor(NEAR_TOUCH_ARC * diameter / du) + 3
    tree = cKDTree(pts)
    reach = float(np.nextafter(diameter, np.inf))
    best = (math.inf, -1, -1)
    for lo in range(0, n, _CHUNK):
        dist, idx = tree.query(pts[lo : lo + _CHUNK], k=min(k, n), distance_upper_bound=reach)
        dist, idx = dist.reshape(len(dist), -1), idx.reshape(len(idx), -1)  # (c, k)
        own = np.arange(lo, lo + len(dist))[:, None]
        gap = np.abs(np.where(idx < n, idx, own) - own)
        far = np.minimum(gap, n - gap) * du > NEAR_TOUCH_ARC * diameter
        if far.any():
            flat = int(np.argmin(np.where(far, dist, np.inf)))
            row, col = divmod(flat, dist.shape[1])
            if dist[row, col] < best[0]:
                best = (float(dist[row, col]), lo + row, int(idx[row, col]))
    if best[1] >= 0:
        gap_m, i, j = best[0], min(best[1:]), max(best[1:])
        raise CurveError(
            f"curve {curve.name!r} nearly touches itself: "
            f"u={i * du:.4g} m {pts[i].round(4).tolist()} "
            f"and u={j * du:.4g} m {pts[j].round(4).tolist()} are {gap_m:.4g} m apart, less "
            f"than a robot diameter {diameter:g} m"
        )
