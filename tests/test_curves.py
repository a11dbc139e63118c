"""Tests for curve_env.curves: arc length, projection vs brute force, hints, gaps, specs."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray
from scipy.interpolate import BSpline, make_interp_spline
from scipy.special import ellipe

from curve_env import curves
from curve_env.curves import builtin
from curve_env.curves.bspline import bspline
from curve_env.curves.implicit import implicit
from curve_env.curves.parametric import parametric
from curve_env.curves.polyline import polyline
from tests.test_curves_malformed import accordion

FINE = 200_000
"""samples of the true curve used by the brute-force search"""


# ---------------------------------------------------------------- true curves (not the library)
def _polar(
    center: tuple[float, float], r: Callable[[NDArray], NDArray]
) -> Callable[[NDArray], NDArray]:
    def g(t: NDArray) -> NDArray:
        th = 2 * np.pi * t
        return np.asarray(center) + r(th)[:, None] * np.stack([np.cos(th), np.sin(th)], axis=1)

    return g


def _periodic_bspline(ctrl: list, k: int = 3) -> Callable[[NDArray], NDArray]:
    p = np.asarray(ctrl, dtype=float)
    n = len(p)
    spl = BSpline(np.arange(-k, n + k + 1, dtype=float), np.vstack([p, p[:k]]), k)
    return lambda t: spl(t * n)


def _interp_bspline(points: list) -> Callable[[NDArray], NDArray]:
    p = np.asarray(points, dtype=float)
    closed = np.vstack([p, p[:1]])
    x = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    spl = make_interp_spline(x, closed, k=3, bc_type="periodic")
    return lambda t: spl(t * x[-1])


def _cassini(cx: float, cy: float, c: float, a: float) -> Callable[[NDArray], NDArray]:
    def r(th: NDArray) -> NDArray:
        c2 = c * c * np.cos(2 * th)
        return np.sqrt(c2 + np.sqrt(c2 * c2 + a**4 - c**4))

    return _polar((cx, cy), r)


def _superellipse(
    cx: float, cy: float, a: float, b: float, n: float
) -> Callable[[NDArray], NDArray]:
    def g(t: NDArray) -> NDArray:
        th = 2 * np.pi * t
        c, s = np.cos(th), np.sin(th)
        return np.stack(
            [
                cx + a * np.sign(c) * np.abs(c) ** (2 / n),
                cy + b * np.sign(s) * np.abs(s) ** (2 / n),
            ],
            axis=1,
        )

    return g


def _rounded_rectangle_points(w: float, h: float, r: float, n: int) -> NDArray:
    """Dense closed sampling (n, 2) of the rounded rectangle about the arena centre [m]."""
    sx, sy = w / 2 - r, h / 2 - r
    corners = np.array([(sx, sy), (-sx, sy), (-sx, -sy), (sx, -sy)])
    parts = []
    for k in range(4):
        a0 = 0.5 * np.pi * k
        th = np.linspace(a0, a0 + 0.5 * np.pi, n // 8, endpoint=False)
        parts.append(corners[k] + r * np.stack([np.cos(th), np.sin(th)], axis=1))
        out = np.array([np.cos(a0 + 0.5 * np.pi), np.sin(a0 + 0.5 * np.pi)]) * r
        start, end = corners[k] + out, corners[(k + 1) % 4] + out
        parts.append(start + np.linspace(0, 1, n // 8, endpoint=False)[:, None] * (end - start))
    return np.vstack(parts) + np.array(builtin.CENTRE)


def _true_points(name: str) -> NDArray:
    """(FINE, 2) samples of the true curve behind built-in `name` [m] (polylines: None)."""
    t = np.arange(FINE) / FINE
    cx, cy = builtin.CENTRE
    g = {
        "circle": _polar((cx, cy), lambda th: 0.5 + 0 * th),
        "ellipse": lambda t: np.stack(
            [cx + 0.7 * np.cos(2 * np.pi * t), cy + 0.45 * np.sin(2 * np.pi * t)], axis=1
        ),
        "warehouse_loop": _periodic_bspline(builtin.WAREHOUSE_CONTROL),
        "flower": _polar((cx, cy), lambda th: 0.5 + 0.08 * np.cos(5 * th)),
        "peanut": _cassini(cx, cy, 0.55, 0.5775),
        "bspline_loop": _interp_bspline(builtin.BLOB_POINTS),
        "parametric_loop": _polar((1.05, 0.75), lambda th: 0.45 + 0.18 * np.cos(th)),
        "implicit_loop": _superellipse(cx, cy, 0.7, 0.45, 4.0),
    }.get(name)
    if g is not None:
        return g(t)
    if name == "rounded_rectangle":
        return _rounded_rectangle_points(1.5, 1.0, 0.2, FINE)
    return np.asarray(
        {"station_loop": builtin.STATION_POINTS, "polyline_loop": builtin.POLYGON_POINTS}[name],
        float,
    )


def brute_force(true: NDArray, p: NDArray) -> NDArray:
    """Unsigned distance (n,) from `p` (n, 2) to the closed polyline `true` (F, 2): exhaustive
    nearest sample, then the exact distance to the segments around it."""
    a, b = true, np.roll(true, -1, axis=0)
    ab = b - a
    ab2 = (ab * ab).sum(axis=1)
    out = np.empty(len(p))
    for i, q in enumerate(p):
        j = int(np.argmin(((true - q) ** 2).sum(axis=1)))
        k = np.arange(j - 3, j + 3) % len(true)
        t = np.clip(((q - a[k]) * ab[k]).sum(axis=1) / ab2[k], 0.0, 1.0)
        d = q - (a[k] + t[:, None] * ab[k])
        out[i] = math.sqrt(float(np.min((d * d).sum(axis=1))))
    return out


def inside(poly: NDArray, p: NDArray) -> NDArray:
    """Even-odd point-in-polygon test (n,) for `p` (n, 2) against closed `poly` (F, 2)."""
    a, b = poly, np.roll(poly, -1, axis=0)
    out = np.zeros(len(p), dtype=bool)
    for i, (x, y) in enumerate(p):
        cross = (a[:, 1] > y) != (b[:, 1] > y)
        xs = a[cross, 0] + (y - a[cross, 1]) * (b[cross, 0] - a[cross, 0]) / (
            b[cross, 1] - a[cross, 1]
        )
        out[i] = np.count_nonzero(xs > x) % 2 == 1
    return out


NAMES = curves.available()


@pytest.fixture(scope="module")
def made() -> dict[str, curves.Curve]:
    return {name: curves.make(name) for name in NAMES}


def _queries(
    curve: curves.Curve, rng: np.random.Generator, n_near: int = 40, n_far: int = 20
) -> NDArray:
    u = rng.uniform(0, curve.length, n_near)
    near = curve.point(u) + rng.normal(0, 0.03, n_near)[:, None] * curve.normal(u)
    xmin, ymin, xmax, ymax = curve.bounds
    far = rng.uniform([xmin - 0.5, ymin - 0.5], [xmax + 0.5, ymax + 0.5], (n_far, 2))
    return np.vstack([near, far])


# ---------------------------------------------------------------- analytic shapes
def test_circle_length_and_projection_analytic() -> None:
    c = curves.make("circle", radius=0.5)
    assert abs(c.length - math.pi) / math.pi < 1e-6
    rng = np.random.default_rng(1)
    p = rng.uniform([0, 0], [2, 1.5], (500, 2))
    rel = p - np.array([1.0, 0.75])
    r = np.linalg.norm(rel, axis=1)
    p, rel, r = p[r > 0.05], rel[r > 0.05], r[r > 0.05]
    proj = c.project(p)
    assert np.abs(proj.distance - (r - 0.5)).max() < 1e-6
    assert np.abs(np.linalg.norm(proj.point - [1.0, 0.75], axis=1) - 0.5).max() < 1e-6
    # The closest point of the polyline slides along the curve by up to |d| h / R from the
    # radial one (its segment normals tilt by up to h / 2R): a few 1e-5 m within 5 cm.
    h = float(np.diff(c.arc).max())
    u = np.mod(np.arctan2(rel[:, 1], rel[:, 0]), 2 * np.pi) * 0.5
    assert (np.abs(c.arc_gap(u, proj.u)) <= np.abs(r - 0.5) * h / 0.5 + 1e-7).all()
    assert np.abs(c.curvature(proj.u) - 2.0).max() < 1e-4
    t_expected = np.stack([-rel[:, 1], rel[:, 0]], axis=1) / r[:, None]
    assert (
        np.linalg.norm(proj.tangent - t_expected, axis=1) <= np.abs(r - 0.5) * h / 0.25 + 1e-6
    ).all()


def test_ellipse_length_analytic() -> None:
    for a, b in ((0.7, 0.45), (0.6, 0.2)):
        e = curves.make("ellipse", semi_axes=(a, b))
        exact = 4 * a * ellipe(1 - (b / a) ** 2)
        assert abs(e.length - exact) / exact < 1e-6
        assert abs(e.min_radius - b * b / a) / (b * b / a) < 1e-3


def test_ellipse_projection_analytic() -> None:
    a, b = 0.7, 0.45
    e = curves.make("ellipse")
    th = np.linspace(0, 2 * np.pi, 37)[:-1]
    on = np.stack([1.0 + a * np.cos(th), 0.75 + b * np.sin(th)], axis=1)
    nrm = np.stack([b * np.cos(th), a * np.sin(th)], axis=1)
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    h = float(np.diff(e.arc).max())
    for offset in (-0.1, 0.02, 0.3):
        proj = e.project(on + offset * nrm)
        assert np.abs(proj.distance - offset).max() < 1e-6
        # The polyline's closest point slides by up to |d| h / R along the curve (see the circle).
        assert np.linalg.norm(proj.point - on, axis=1).max() < abs(offset) * h / e.min_radius + 1e-6


# ---------------------------------------------------------------- every built-in
def test_available_lists_every_kind() -> None:
    required = {
        "circle",
        "ellipse",
        "rounded_rectangle",
        "warehouse_loop",
        "flower",
        "peanut",
        "station_loop",
    }
    assert required <= set(NAMES)
    assert {builtin.kind(n) for n in NAMES} == {"polyline", "bspline", "parametric", "implicit"}


@pytest.mark.parametrize("name", NAMES)
def test_builtin_fits_robots(made: dict, name: str) -> None:
    c = made[name]
    c.check_for_robots(arena=(2.0, 1.5), robot_radius=0.035)
    assert 0.2 <= c.spacing <= 0.3
    assert abs(c.length / c.spacing - round(c.length / c.spacing)) < 1e-9
    assert c.orientation == 1


@pytest.mark.parametrize("name", NAMES)
def test_projection_matches_brute_force(made: dict, name: str) -> None:
    c = made[name]
    true = _true_points(name)
    rng = np.random.default_rng(abs(hash(name)) % 2**32)
    p = _queries(c, rng)
    proj = c.project(p)
    expected = brute_force(true, p)
    assert np.abs(np.abs(proj.distance) - expected).max() < 1e-6
    assert np.allclose(np.linalg.norm(p - proj.point, axis=1), np.abs(proj.distance), atol=1e-12)
    assert brute_force(true, proj.point).max() < 1e-6
    away = expected > 1e-6
    assert np.array_equal(proj.distance[away] < 0, inside(true, p[away]))


@pytest.mark.parametrize("name", NAMES)
def test_hinted_projection_follows_global_along_walk(made: dict, name: str) -> None:
    c = made[name]
    rng = np.random.default_rng(7)
    n = 16
    u = rng.uniform(0, c.length, n)
    p = c.point(u) + rng.uniform(-0.02, 0.02, n)[:, None] * c.normal(u)
    hint = c.project(p).u
    for _ in range(150):
        proj = c.project(p)
        step = 0.005 * c.tangent(proj.u) + rng.normal(0, 0.002, (n, 2))
        # Stay within 3 cm of the curve: pull back towards it when drifting out.
        step -= (
            0.3
            * np.clip(np.abs(proj.distance) - 0.02, 0, None)[:, None]
            * (p - proj.point)
            / np.maximum(np.abs(proj.distance), 1e-12)[:, None]
        )
        p = p + step
        local, exact = c.project(p, hint=hint), c.project(p)
        assert np.abs(local.distance - exact.distance).max() < 1e-9
        assert np.abs(c.arc_gap(local.u, exact.u)).max() < 0.02
        hint = local.u


@pytest.mark.parametrize("name", NAMES)
def test_batch_equals_per_point(made: dict, name: str) -> None:
    c = made[name]
    p = _queries(c, np.random.default_rng(3), n_near=15, n_far=10)
    batch = c.project(p)
    for i, q in enumerate(p):
        one = c.project(q[None, :])
        assert one.u[0] == batch.u[i] and one.distance[0] == batch.distance[i]
        assert np.array_equal(one.point[0], batch.point[i])
    hinted = c.project(p, hint=batch.u)
    for i, q in enumerate(p):
        one = c.project(q[None, :], hint=batch.u[i : i + 1])
        assert one.u[0] == hinted.u[i]


@pytest.mark.parametrize("name", NAMES)
def test_arc_gap_antisymmetric_and_wrapping(made: dict, name: str) -> None:
    c = made[name]
    L = c.length
    rng = np.random.default_rng(5)
    ui, uj = rng.uniform(0, L, 1000), rng.uniform(0, L, 1000)
    g = c.arc_gap(ui, uj)
    assert ((g >= -L / 2) & (g < L / 2)).all()
    edge = np.isclose(np.abs(g), L / 2)
    assert np.allclose(g[~edge], -c.arc_gap(uj, ui)[~edge], atol=1e-12)
    assert np.isclose(c.arc_gap(L - 0.01, 0.02), 0.03)
    assert np.isclose(c.arc_gap(0.02, L - 0.01), -0.03)
    assert np.isclose(c.arc_gap(0.0, L / 2), -L / 2)
    assert (c.arc_gap(np.zeros(5), [-1e-17, -1e-300, 0.0, L, -L]) < L / 2).all()
    assert c.project(np.zeros((0, 2))).u.shape == (0,)
    assert np.allclose(c.point(ui + L), c.point(ui), atol=1e-12)
    assert np.allclose(c.ahead(L - 0.01, 0.03), c.point(0.02), atol=1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_point_tangent_normal_consistent(made: dict, name: str) -> None:
    c = made[name]
    u = np.random.default_rng(11).uniform(0, c.length, 200)
    t, n = c.tangent(u), c.normal(u)
    assert np.allclose(np.linalg.norm(t, axis=1), 1.0) and np.allclose(
        (t * n).sum(axis=1), 0.0, atol=1e-12
    )
    assert np.allclose(n, np.stack([-t[:, 1], t[:, 0]], axis=1))
    eps = 2e-3
    fd = (c.point(u + eps) - c.point(u - eps)) / (2 * eps)
    fd /= np.linalg.norm(fd, axis=1)[:, None]
    if builtin.kind(name) == "polyline":
        # Between vertices the tangent blends the vertex bisectors; it still points along travel.
        assert ((fd * t).sum(axis=1) > 0.5).all()
        assert np.allclose(c.tangent(c.arc[:-1]), _bisectors(c.vertices), atol=1e-12)
    else:
        assert np.abs(1 - (fd * t).sum(axis=1)).max() < 1e-5
        # Curvature matches the turning of the tangent.
        dt = (c.tangent(u + eps) - c.tangent(u - eps)) / (2 * eps)
        kappa = (dt * n).sum(axis=1)
        assert np.allclose(kappa, c.curvature(u), atol=0.05 * np.abs(c.curvature(u)).max())


def _bisectors(v: NDArray) -> NDArray:
    d = np.roll(v, -1, axis=0) - v
    d /= np.linalg.norm(d, axis=1)[:, None]
    b = np.roll(d, 1, axis=0) + d
    return b / np.linalg.norm(b, axis=1)[:, None]


@pytest.mark.parametrize("name", NAMES)
def test_resample_keeps_length_and_profile(made: dict, name: str) -> None:
    c = made[name]
    r = c.resample(400)
    assert len(r.vertices) == 400
    assert abs(r.length - c.length) / c.length < 1e-3
    assert r.spacing == c.spacing
    frac = np.linspace(0, 0.999, 50)
    assert np.allclose(r.speed_scale(frac * r.length), c.speed_scale(frac * c.length), atol=0.05)


@pytest.mark.parametrize("name", NAMES)
def test_save_load_round_trip(made: dict, name: str, tmp_path) -> None:
    c = made[name]
    # Resampling a polygon puts a 90 deg turn on a 1 cm segment: too sharp for robots to load.
    sources = [c] + [r for r in [c.resample(400)] if r.min_radius >= 0.035]
    for source in sources:
        path = tmp_path / f"{name}.json"
        curves.save(source, path)
        back = curves.load(path)
        assert np.array_equal(back.vertices, source.vertices)
        assert back.spacing == source.spacing and back.name == source.name
        u = np.linspace(0, source.length, 97, endpoint=False)
        assert np.allclose(back.speed_scale(u), source.speed_scale(u))


# ---------------------------------------------------------------- speed profiles
def test_station_loop_density_profile_slows_at_stations(made: dict) -> None:
    c = made["station_loop"]
    u = c.arc[:-1]
    x = np.abs(c.vertices[:, 0] - 1.0)
    s = c.speed_scale(u)
    assert s[x < 0.2].max() < 0.5
    assert s[x > 0.3].min() > 1.0
    assert np.isclose(np.mean(np.diff(c.arc)), c.length / len(c.vertices))


def test_explicit_and_callable_profiles() -> None:
    c = curves.make("circle", speed_profile=[[0.0, 1.0], [1.0, 0.5]])
    assert np.isclose(c.speed_scale(0.5), 0.75)
    assert np.isclose(c.speed_scale(c.length - 0.5 * (c.length - 1.0)), 0.75)  # periodic
    f = curves.make("circle", speed_profile=lambda u: 1.0 + 0.5 * np.sin(u))
    assert np.isclose(f.speed_scale(1.0), 1.0 + 0.5 * math.sin(1.0))
    assert np.allclose(
        f.resample(400).speed_scale([0.0, 1.0]), f.speed_scale([0.0, 1.0]), atol=1e-3
    )
    for bad in ([[0.0, -1.0]], [[0.0, 1.0], [0.0, 2.0]], [[100.0, 1.0]], "fast", lambda u: 0 * u):
        with pytest.raises(ValueError, match="speed_profile"):
            curves.make("circle", speed_profile=bad)


# ---------------------------------------------------------------- kinds built directly
def test_kinds_from_python_objects() -> None:
    square = [(0.5, 0.5), (1.5, 0.5), (1.5, 1.0), (0.5, 1.0)]
    p = polyline(square + [square[0]])
    assert len(p.vertices) == 4 and np.isclose(p.length, 3.0)
    cw = polyline(square[::-1])
    assert cw.orientation == -1
    q = cw.project(np.array([[1.0, 0.75], [1.0, 0.3]]))
    assert np.allclose(q.distance, [-0.25, 0.2])  # > 0 outside whatever the orientation
    b = bspline(square)
    assert b.orientation == 1 and b.min_radius > 0.1
    scalar = parametric(
        lambda t: (1 + 0.3 * math.cos(2 * math.pi * t), 0.75 + 0.3 * math.sin(2 * math.pi * t))
    )
    assert abs(scalar.length - 0.6 * math.pi) < 1e-6
    imp = implicit(lambda x, y: (x - 1) ** 2 + (y - 0.75) ** 2 - 0.09)
    assert abs(imp.length - 0.6 * math.pi) < 1e-6
    assert isinstance(imp, curves.ImplicitCurve)
    assert np.allclose(imp.value([[1.3, 0.75]]), 0.0, atol=1e-12)
    assert np.allclose(imp.gradient([[1.3, 0.75]]), [[0.6, 0.0]], atol=1e-6)


def test_make_rejects_unknown_parameters() -> None:
    with pytest.raises(ValueError, match="allowed"):
        curves.make("circle", radius=0.4, colour="red")
    with pytest.raises(ValueError, match="available"):
        curves.make("hexagonal_dodecahedron")


def test_load_accepts_every_form(tmp_path) -> None:
    c = curves.make("flower")
    assert curves.load(c) is c
    assert np.array_equal(curves.load("flower").vertices, c.vertices)
    spec = {"type": "builtin", "name": "circle", "params": {"radius": 0.4}, "spacing": 0.2}
    assert np.isclose(curves.load(spec).length, 0.8 * math.pi, rtol=1e-6)
    csv = tmp_path / "loop.csv"
    csv.write_text("x,y\n0.5,0.5\n1.5,0.5\n1.5,1.0\n0.5,1.0\n")
    assert np.isclose(curves.load(csv).length, 3.0)
    csv.write_text("0.5, 0.5\n1.5, 0.5\n\n1.5, 1.0\n0.5, 1.0\n0.5, 0.5\n")  # no header, closed
    assert np.array_equal(
        curves.load(csv).vertices, [[0.5, 0.5], [1.5, 0.5], [1.5, 1.0], [0.5, 1.0]]
    )
    arcs = tmp_path / "arcs.svg"
    arcs.write_text(
        '<svg xmlns="http://www.w3.org/2000/svg" width="2000" height="1500">'
        '<path d="M 1400 750 A 400 400 0 0 0 600 750 A 400 400 0 0 0 1400 750 Z"/></svg>'
    )
    a = curves.load(arcs)
    assert abs(a.length - 0.8 * math.pi) < 1e-6 and a.orientation == 1
    assert np.abs(np.linalg.norm(a.vertices - [1.0, 0.75], axis=1) - 0.4).max() < 1e-9
    svg = tmp_path / "loop.svg"
    svg.write_text(
        '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 2000 1500">'
        '<path d="M 500 500 L 1500 500 L 1500 1000 L 500 1000 Z"/></svg>'
    )
    s = curves.load(svg)
    assert np.isclose(s.length, 3.0) and s.orientation == -1  # y flipped
    (tmp_path / "spec.json").write_text('{"type": "svg", "path": "loop.svg", "scale": 0.0005}')
    assert np.isclose(curves.load(tmp_path / "spec.json").length, 1.5)
    e = curves.load({"type": "implicit", "expression": "((x-1)/0.5)**2 + ((y-0.75)/0.3)**2 - 1"})
    assert abs(e.length - 4 * 0.5 * ellipe(1 - 0.36)) < 1e-6


# ---------------------------------------------------------------- hypothesis: random star loops
@st.composite
def star_loops(draw: st.DrawFn) -> NDArray:
    n = draw(st.integers(5, 10))
    radii = draw(st.lists(st.floats(0.3, 0.5), min_size=n, max_size=n))
    jitter = draw(st.lists(st.floats(-0.2, 0.2), min_size=n, max_size=n))
    th = 2 * np.pi * (np.arange(n) + np.asarray(jitter)) / n
    r = np.asarray(radii)
    return np.stack([1.0 + r * np.cos(th), 0.75 + r * np.sin(th)], axis=1)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(ctrl=star_loops(), seed=st.integers(0, 2**16))
def test_random_loops_projection_and_gaps(ctrl: NDArray, seed: int) -> None:
    c = bspline(ctrl)
    true = _periodic_bspline(ctrl.tolist())(np.arange(50_000) / 50_000)
    rng = np.random.default_rng(seed)
    p = _queries(c, rng, n_near=15, n_far=5)
    proj = c.project(p)
    assert np.abs(np.abs(proj.distance) - brute_force(true, p)).max() < 1e-6
    local = c.project(p + 0.002, hint=proj.u)
    exact = c.project(p + 0.002)
    near = np.abs(exact.distance) < 0.03
    assert np.abs(local.distance - exact.distance)[near].max(initial=0) < 1e-9
    ui, uj = rng.uniform(0, c.length, 50), rng.uniform(0, c.length, 50)
    g = c.arc_gap(ui, uj)
    assert np.allclose(g, -c.arc_gap(uj, ui)) and (np.abs(g) <= c.length / 2).all()
    assert np.allclose(c.arc_gap(ui, ui + c.length), 0.0, atol=1e-9)


def test_track_matches_project_and_rejects_what_project_rejects():
    curve = curves.make("circle")
    rng = np.random.default_rng(3)
    pts = rng.uniform(0.2, 1.8, (50, 2))
    hint = curve.project(pts).u
    moved = pts + rng.normal(0, 0.003, pts.shape)
    u, d, q, t = curve.track(moved, hint)
    ref = curve.project(moved, hint=hint)
    np.testing.assert_array_equal(u, ref.u)
    np.testing.assert_array_equal(d, ref.distance)
    np.testing.assert_array_equal(q, ref.point)
    np.testing.assert_array_equal(t, ref.tangent)
    bad = moved.copy()
    bad[4, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        curve.track(bad, hint)
    with pytest.raises(ValueError, match="hint"):
        curve.track(moved, hint[:-1])


# ---------------------------------------------------------------- hostile but valid input
def test_bom_and_cr_only_files_keep_every_point(tmp_path) -> None:
    square = [[0.5, 0.5], [1.5, 0.5], [1.5, 1.0], [0.5, 1.0]]
    body = "".join(f"{x},{y}\n" for x, y in square)
    for name, data in (
        ("bom.csv", b"\xef\xbb\xbf" + body.encode()),  # no header: the BOM must not eat row 1
        ("cr.csv", body.replace("\n", "\r").encode()),
        ("crlf.csv", ("x,y\r\n" + body.replace("\n", "\r\n")).encode()),
    ):
        (tmp_path / name).write_bytes(data)
        assert np.array_equal(curves.load(tmp_path / name).vertices, square), name
    (tmp_path / "bom.json").write_bytes(b'\xef\xbb\xbf{"type": "circle", "radius": 0.4}')
    assert np.isclose(curves.load(tmp_path / "bom.json").length, 0.8 * math.pi, rtol=1e-6)


def _svg(body: str) -> str:
    return f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 2000 1500">{body}</svg>'


def test_svg_transforms_of_path_and_ancestors_are_applied(tmp_path) -> None:
    plain = tmp_path / "plain.svg"
    plain.write_text(_svg('<path d="M 500 500 L 1500 500 L 1500 1000 L 500 1000 Z"/>'))
    moved = tmp_path / "moved.svg"  # the same square: unit square, scaled, stretched, shifted
    moved.write_text(_svg(
        '<g transform="translate(400 300)"><g transform="scale(2 1)">'
        '<path transform="translate(50 200) scale(500)" d="M 0 0 L 1 0 L 1 1 L 0 1 Z"/>'
        "</g></g>"
    ))
    assert np.allclose(curves.load(moved).vertices, curves.load(plain).vertices, atol=1e-12)
    # A circle of radius 100 units stretched 4 x 2: an ellipse with semi-axes 0.4 m, 0.2 m,
    # still sampled within the sagitta tolerance after the stretch.
    ellipse = tmp_path / "ellipse.svg"
    ellipse.write_text(_svg(
        '<g transform="translate(1000 750) rotate(90) scale(4 2)">'
        '<path d="M 100 0 A 100 100 0 0 0 -100 0 A 100 100 0 0 0 100 0 Z"/></g>'
    ))
    v = curves.load(ellipse).vertices - [1.0, 0.75]
    # rotate(90) maps (x, y) -> (-y, x): the 0.4 m axis lies along y
    assert np.abs((v[:, 0] / 0.2) ** 2 + (v[:, 1] / 0.4) ** 2 - 1).max() < 1e-9
    mids = 0.5 * (v + np.roll(v, -1, axis=0))
    assert np.abs(np.hypot(mids[:, 0] / 0.2, mids[:, 1] / 0.4) - 1).max() * 0.4 < 2e-7


def test_sweep_agrees_with_all_pairs_on_degenerate_polygons() -> None:
    """Integer-grid polygons (collinear runs, vertical edges, touching vertices) and the
    accordion that sends `check_closed_polyline` to the sweep: the same verdict as testing every
    pair of non-adjacent segments."""
    from curve_env.curves.sweep import first_crossing
    from curve_env.curves.validate import CurveError, check_closed_polyline, segments_intersect

    rng = np.random.default_rng(7)
    tested = crossing = 0
    for _ in range(3000):
        m = int(rng.integers(3, 10))
        v = rng.integers(0, 4, (m, 2)).astype(float)
        try:
            check_closed_polyline(v)
        except CurveError as exc:
            if "intersects" not in str(exc):
                continue  # duplicate points, fold-back, zero area: rejected before any sweep
        i, j = np.triu_indices(m, 2)
        keep = (j - i) < m - 1
        i, j = i[keep], j[keep]
        brute = segments_intersect(v[i], v[(i + 1) % m], v[j], v[(j + 1) % m]).any()
        assert (first_crossing(v) is not None) == brute, v.tolist()
        tested += 1
        crossing += brute
    assert tested > 1000 and 0.2 < crossing / tested < 0.9
    for crosses in (False, True):
        v = accordion(5000, 1e-5, crosses)
        assert (first_crossing(v) is not None) == crosses
        with pytest.raises(CurveError, match="intersects" if crosses else "zero area"):
            check_closed_polyline(v)


def test_counts_are_capped_before_work() -> None:
    from curve_env.config import EnvConfig
    from curve_env.curves.validate import MAX_VERTICES

    with pytest.raises(ValueError, match="curve_resolution"):
        EnvConfig.from_kwargs(curve_resolution=MAX_VERTICES + 1)
    assert EnvConfig.from_kwargs(curve_resolution=MAX_VERTICES).curve_resolution == MAX_VERTICES
    with pytest.raises(ValueError, match="m must be"):
        curves.make("circle").resample(MAX_VERTICES + 1)
    with pytest.raises(ValueError, match="cap"):
        curves.Curve(np.zeros((MAX_VERTICES + 1, 2)))


@pytest.mark.parametrize("gap", [0.02, 0.05, 0.065, 0.08, 0.12])
def test_near_touch_reports_the_gap_between_arms(gap: float) -> None:
    """A U whose arms are `gap` [m] apart: rejected, naming about that gap, below a robot
    diameter (0.07 m); accepted above (the bounded nearest-neighbour search finds the pair)."""
    y = 0.71
    c = polyline([[0.3, 0.3], [1.7, 0.3], [1.7, y], [0.6, y], [0.6, y + gap], [1.7, y + gap],
                  [1.7, 1.2], [0.3, 1.2]])
    if gap >= 0.07:
        c.check_for_robots(arena=(2.0, 1.5), robot_radius=0.035)
        return
    with pytest.raises(curves.CurveError, match="nearly touches") as err:
        c.check_for_robots(arena=(2.0, 1.5), robot_radius=0.035)
    found = float(str(err.value).split(" m apart")[0].rsplit(" ", 1)[-1])
    assert gap - 1e-9 <= found <= math.hypot(gap, 0.07 / 8) + 1e-9
