"""Built-in curves sized for the 2.0 m x 1.5 m arena (origin lower-left, centre (1.0, 0.75))."""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from curve_env.curves.base import Curve, SpeedProfile
from curve_env.curves.bspline import bspline
from curve_env.curves.implicit import implicit
from curve_env.curves.parametric import parametric
from curve_env.curves.polyline import polyline
from curve_env.curves.validate import CurveError, real, shown

DEFAULT_SPACING = 0.25
"""target gap u_d between robots [m]; built-ins round it so that L / u_d is an integer"""
CENTRE = (1.0, 0.75)
"""arena centre [m]"""

Pair = tuple[float, float]


def _number(value: Any, key: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    x = real(value, f"parameter {key!r}")
    if not lo < x < hi:
        raise CurveError(f"parameter {key!r} must be in ({lo:g}, {hi:g}), got {shown(value)}")
    return x


def _pair(value: Any, key: str, positive: bool = False) -> NDArray[np.float64]:
    if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__len__") or len(value) != 2:
        raise CurveError(f"parameter {key!r} must be a pair [a, b], got {shown(value)}")
    lo = 0.0 if positive else -1e6
    return np.array([_number(c, key, lo, 1e6) for c in value])


def circle(
    *,
    center: Pair = CENTRE,
    radius: float = 0.5,
    name: str = "circle",
    spacing: float | None = None,
    speed_profile: SpeedProfile = None,
    spec: dict | None = None,
) -> Curve:
    """Circle of `radius` [m] about `center` [m], counter-clockwise from angle 0."""
    c, r = _pair(center, "center"), _number(radius, "radius", 0.0, 1e6)
    return parametric(
        lambda t: c + r * np.stack([np.cos(2 * np.pi * t), np.sin(2 * np.pi * t)], axis=-1),
        name=name,
        spacing=spacing,
        speed_profile=speed_profile,
        spec=spec,
    )


def ellipse(
    *,
    center: Pair = CENTRE,
    semi_axes: Pair = (0.7, 0.45),
    angle: float = 0.0,
    name: str = "ellipse",
    spacing: float | None = None,
    speed_profile: SpeedProfile = None,
    spec: dict | None = None,
) -> Curve:
    """Ellipse with `semi_axes` (a, b) [m] about `center` [m], major axis at `angle` [rad],
    counter-clockwise from the end of the major axis."""
    c, (a, b) = _pair(center, "center"), _pair(semi_axes, "semi_axes", positive=True)
    phi = _number(angle, "angle", -1e6, 1e6)
    rot = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])

    def g(t: NDArray) -> NDArray:
        local = np.stack([a * np.cos(2 * np.pi * t), b * np.sin(2 * np.pi * t)], axis=-1)
        return c + local @ rot.T

    return parametric(g, name=name, spacing=spacing, speed_profile=speed_profile, spec=spec)


def rounded_rectangle(
    *,
    center: Pair = CENTRE,
    size: Pair = (1.5, 1.0),
    corner_radius: float = 0.2,
    name: str = "rounded_rectangle",
    spacing: float | None = None,
    speed_profile: SpeedProfile = None,
    spec: dict | None = None,
) -> Curve:
    """Rectangle of `size` (w, h) [m] about `center` [m] with quarter-circle corners of
    `corner_radius` [m]; counter-clockwise from the middle of the right side."""
    c, (w, h) = _pair(center, "center"), _pair(size, "size", positive=True)
    r = _number(corner_radius, "corner_radius", 0.0, 1e6)
    if 2 * r >= min(w, h):
        raise CurveError(
            f"parameter 'corner_radius' {r:g} m must be below half of min(size) {min(w, h) / 2:g} m"
        )
    sx, sy = w / 2 - r, h / 2 - r  # half straight lengths [m]
    quarter = 0.5 * math.pi * r
    # Pieces in travel order: (kind, length, anchor, heading); a line starts at its anchor with
    # that heading, an arc is centred at its anchor and starts at that polar angle.
    pieces = []
    corners = [(sx, sy), (-sx, sy), (-sx, -sy), (sx, -sy)]
    straights = [2 * sy, 2 * sx, 2 * sy, 2 * sx]
    start = [(sx + r, -sy), (sx, sy + r), (-sx - r, sy), (-sx, -sy - r)]
    for k in range(4):
        heading = 0.5 * math.pi * (k + 1)
        pieces.append(("line", straights[k], np.array(start[k]), heading))
        pieces.append(("arc", quarter, np.array(corners[k]), heading - 0.5 * math.pi))
    lengths = np.array([p[1] for p in pieces])
    edges = np.concatenate([[0.0], np.cumsum(lengths)])
    total = float(edges[-1])
    offset = 0.5 * straights[0]  # start in the middle of the right side [m]

    def g(t: NDArray) -> NDArray:
        s = np.mod(np.asarray(t, dtype=np.float64) * total + offset, total)
        k = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, len(pieces) - 1)
        out = np.empty(s.shape + (2,))
        for j, (kind, _, anchor, heading) in enumerate(pieces):
            sel = k == j
            ds = s[sel] - edges[j]
            if kind == "line":
                out[sel] = anchor + ds[:, None] * np.array([math.cos(heading), math.sin(heading)])
            else:
                ang = heading + ds / r
                out[sel] = anchor + r * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        return c + out

    return parametric(g, name=name, spacing=spacing, speed_profile=speed_profile, spec=spec)


WAREHOUSE_CONTROL = [
    (0.30, 0.30),
    (1.00, 0.22),
    (1.70, 0.30),
    (1.80, 0.75),
    (1.72, 1.22),
    (1.38, 1.28),
    (1.18, 0.80),
    (0.98, 0.78),
    (0.80, 1.25),
    (0.35, 1.24),
    (0.20, 0.78),
]
"""control points of the warehouse loop [m]: a loop with a notch (concave part, tight bend)"""


def warehouse_loop(
    *,
    control_points: list = WAREHOUSE_CONTROL,
    name: str = "warehouse_loop",
    spacing: float | None = None,
    speed_profile: SpeedProfile = None,
    spec: dict | None = None,
) -> Curve:
    """Non-convex periodic cubic B-spline through a warehouse-like loop with a notch."""
    return bspline(
        control_points, name=name, spacing=spacing, speed_profile=speed_profile, spec=spec
    )


def flower(
    *,
    center: Pair = CENTRE,
    r0: float = 0.5,
    amplitude: float = 0.08,
    petals: int = 5,
    name: str = "flower",
    spacing: float | None = None,
    speed_profile: SpeedProfile = None,
    spec: dict | None = None,
) -> Curve:
    """Polar flower r(theta) = r0 + amplitude cos(petals theta) [m] about `center` [m]."""
    c = _pair(center, "center")
    r0 = _number(r0, "r0", 0.0, 1e6)
    a = _number(amplitude, "amplitude", 0.0, r0)
    if (
        isinstance(petals, bool)
        or not isinstance(petals, (int, np.integer))
        or not 1 <= petals <= 64
    ):
        raise CurveError(f"parameter 'petals' must be an integer in [1, 64], got {shown(petals)}")

    def g(t: NDArray) -> NDArray:
        th = 2 * np.pi * np.asarray(t)
        r = r0 + a * np.cos(petals * th)
        return c + r[..., None] * np.stack([np.cos(th), np.sin(th)], axis=-1)

    return parametric(g, name=name, spacing=spacing, speed_profile=speed_profile, spec=spec)


def limacon(
    *,
    center: Pair = (1.05, 0.75),
    b: float = 0.45,
    a: float = 0.18,
    name: str = "parametric_loop",
    spacing: float | None = None,
    speed_profile: SpeedProfile = None,
    spec: dict | None = None,
) -> Curve:
    """Convex limacon r(theta) = b + a cos(theta) [m] about `center` [m] (needs b >= 2a)."""
    c = _pair(center, "center")
    b = _number(b, "b", 0.0, 1e6)
    a = _number(a, "a", 0.0, b / 2)

    def g(t: NDArray) -> NDArray:
        th = 2 * np.pi * np.asarray(t)
        r = b + a * np.cos(th)
        return c + r[..., None] * np.stack([np.cos(th), np.sin(th)], axis=-1)

    return parametric(g, name=name, spacing=spacing, speed_profile=speed_profile, spec=spec)


def _station_points() -> NDArray[np.float64]:
    """Points (n, 2) [m] of a rounded loop, 4x denser at two stations (bottom and top middle)."""
    box = rounded_rectangle(size=(1.5, 1.0), corner_radius=0.25)
    coarse, fine = 0.05, 0.0125
    us, u = [], 0.0
    while u < box.length - 0.5 * coarse:
        us.append(u)
        p = box.point(u)
        station = abs(p[0] - CENTRE[0]) < 0.25
        u += fine if station else coarse
    return np.round(box.point(np.array(us)), 6)


STATION_POINTS = _station_points().tolist()
"""points of the station loop [m]; dense where robots should slow down"""


def station_loop(
    *,
    points: list = STATION_POINTS,
    name: str = "station_loop",
    spacing: float | None = None,
    speed_profile: SpeedProfile = "density",
    spec: dict | None = None,
) -> Curve:
    """Closed polyline with non-uniform point density: robots slow down where points are dense
    (speed profile "density"), as the paper does with its non-uniform discretization."""
    return polyline(points, name=name, spacing=spacing, speed_profile=speed_profile, spec=spec)


POLYGON_POINTS = [
    (0.30, 0.30),
    (1.00, 0.30),
    (1.00, 0.70),
    (1.70, 0.70),
    (1.70, 1.20),
    (0.30, 1.20),
]
"""an L-shaped (non-convex) polygon [m]"""


def polyline_loop(
    *,
    points: list = POLYGON_POINTS,
    name: str = "polyline_loop",
    spacing: float | None = None,
    speed_profile: SpeedProfile = None,
    spec: dict | None = None,
) -> Curve:
    """Closed polyline through `points` [m], kept exactly (a non-convex L-shaped polygon)."""
    return polyline(points, name=name, spacing=spacing, speed_profile=speed_profile, spec=spec)


BLOB_POINTS = [
    (1.60, 0.75),
    (1.45, 1.15),
    (1.00, 1.20),
    (0.55, 1.10),
    (0.40, 0.70),
    (0.60, 0.35),
    (1.05, 0.45),
    (1.40, 0.30),
]
"""points the interpolating B-spline loop passes through [m]"""


def bspline_loop(
    *,
    points: list = BLOB_POINTS,
    degree: int = 3,
    name: str = "bspline_loop",
    spacing: float | None = None,
    speed_profile: SpeedProfile = None,
    spec: dict | None = None,
) -> Curve:
    """Periodic B-spline interpolating `points` [m] (chord-length parameter)."""
    return bspline(
        points=points,
        degree=degree,
        name=name,
        spacing=spacing,
        speed_profile=speed_profile,
        spec=spec,
    )


def peanut(
    *,
    center: Pair = CENTRE,
    c: float = 0.55,
    a: float = 0.5775,
    name: str = "peanut",
    spacing: float | None = None,
    speed_profile: SpeedProfile = None,
    spec: dict | None = None,
) -> Curve:
    """Cassini oval ((x-cx)^2 + (y-cy)^2)^2 - 2c^2((x-cx)^2 - (y-cy)^2) = a^4 - c^4 [m]: one
    peanut-shaped loop for c < a < c sqrt(2) (the waist narrows as a approaches c)."""
    cx, cy = (float(v) for v in _pair(center, "center"))
    c = _number(c, "c", 0.0, 1e6)
    a = _number(a, "a", c, c * math.sqrt(2.0))
    expression = (
        f"((x - {cx!r})**2 + (y - {cy!r})**2)**2"
        f" - 2 * {c * c!r} * ((x - {cx!r})**2 - (y - {cy!r})**2)"
        f" - {a**4 - c**4!r}"
    )
    return implicit(expression, name=name, spacing=spacing, speed_profile=speed_profile, spec=spec)


def superellipse(
    *,
    center: Pair = CENTRE,
    semi_axes: Pair = (0.7, 0.45),
    exponent: float = 4.0,
    name: str = "implicit_loop",
    spacing: float | None = None,
    speed_profile: SpeedProfile = None,
    spec: dict | None = None,
) -> Curve:
    """Implicit superellipse |(x-cx)/a|^n + |(y-cy)/b|^n = 1 [m], traced from its expression."""
    cx, cy = (float(v) for v in _pair(center, "center"))
    a, b = (float(v) for v in _pair(semi_axes, "semi_axes", positive=True))
    n = _number(exponent, "exponent", 1.0, 10.0)
    expression = f"abs((x - {cx!r}) / {a!r})**{n!r} + abs((y - {cy!r}) / {b!r})**{n!r} - 1"
    return implicit(expression, name=name, spacing=spacing, speed_profile=speed_profile, spec=spec)


_BUILDERS: dict[str, tuple[Callable[..., Curve], str]] = {
    "circle": (circle, "parametric"),
    "ellipse": (ellipse, "parametric"),
    "rounded_rectangle": (rounded_rectangle, "parametric"),
    "warehouse_loop": (warehouse_loop, "bspline"),
    "flower": (flower, "parametric"),
    "peanut": (peanut, "implicit"),
    "station_loop": (station_loop, "polyline"),
    "bspline_loop": (bspline_loop, "bspline"),
    "polyline_loop": (polyline_loop, "polyline"),
    "parametric_loop": (limacon, "parametric"),
    "implicit_loop": (superellipse, "implicit"),
}
"""name -> (builder, kind)"""


def available() -> list[str]:
    """Names of the built-in curves."""
    return list(_BUILDERS)


def kind(name: str) -> str:
    """Curve kind ('polyline', 'bspline', 'parametric', 'implicit') of built-in `name`."""
    return _BUILDERS[_check_name(name)][1]


def parameters(name: str) -> dict[str, Any]:
    """Parameters of built-in `name` with their defaults."""
    sig = inspect.signature(_BUILDERS[_check_name(name)][0])
    return {k: p.default for k, p in sig.parameters.items() if k not in ("name", "spec")}


def _check_name(name: Any) -> str:
    if not isinstance(name, str) or name not in _BUILDERS:
        raise CurveError(f"unknown built-in curve {shown(name)}; available: {', '.join(_BUILDERS)}")
    return name


def make(name: str, **params: Any) -> Curve:
    """Built-in curve `name` (see `available()`) with `params` overriding its defaults.

    Without a "spacing" parameter, u_d is the one nearest DEFAULT_SPACING that makes L / u_d an
    integer (the paper's capacity N = L / u_d).
    """
    allowed = parameters(name)
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise CurveError(
            f"built-in {name!r}: unknown parameter(s) {unknown}; allowed: {sorted(allowed)}"
        )
    spec: dict[str, Any] = {"type": "builtin", "name": name}
    if params:
        spec["params"] = params
    curve = _BUILDERS[name][0](name=name, spec=spec, **params)
    if curve.spacing is None:
        curve.spacing = curve.length / max(1, round(curve.length / DEFAULT_SPACING))
    return curve
