"""The compiled global projection against the k-d tree search it replaced, bit for bit.

The oracle is the former `Curve._project_global`: scipy's `cKDTree` finds the nearest vertex and
the vertices within d0 + h/2 of each point, numpy ranks the candidate segments (ties within a
relative 1e-9 go to the smallest u, equal u to the first candidate in the ball query's order).
The compiled search must pick the same segment and fraction for every point, including the
points where that order decides: at a vertex shared by two segments, at the centre of a circle.
"""

from __future__ import annotations

from itertools import chain

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from curve_env import curves
from curve_env.curves import base


def oracle_global(c: curves.Curve, p: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
    """Segment and fraction (n,) of each point's closest point: the k-d tree search."""
    tree = cKDTree(c.vertices)
    n, m = len(p), len(c.vertices)
    d0, _ = tree.query(p)
    lists = tree.query_ball_point(p, d0 * (1 + 1e-12) + 0.5 * c._h_max + 1e-12,
                                  return_sorted=False)
    counts = np.fromiter(map(len, lists), dtype=np.intp, count=n)
    cand = np.fromiter(chain.from_iterable(lists), dtype=np.intp, count=int(counts.sum()))
    pid = np.repeat(np.arange(n), counts)
    seg = np.concatenate([cand, (cand - 1) % m])
    pid = np.concatenate([pid, pid])
    t, d2 = c._segment_distance(p[pid], seg)
    u = np.mod(c.arc[seg] + t * c._seglen[seg], c.length)
    order = np.lexsort((d2, pid))
    best = d2[order[np.searchsorted(pid[order], np.arange(n))]]
    tie = d2 <= best[pid] * (1 + 1e-9) + 1e-24
    order = np.lexsort((u, ~tie, pid))
    first = order[np.searchsorted(pid[order], np.arange(n))]
    return seg[first], t[first]


def _shapes() -> dict[str, curves.Curve]:
    shapes = {name: curves.make(name) for name in curves.available()}
    shapes["circle_400"] = curves.make("circle").resample(400)
    shapes["square"] = curves.Curve([[0.5, 0.5], [1.5, 0.5], [1.5, 1.3], [0.5, 1.3]])
    shapes["notched"] = curves.Curve([[0.4, 0.4], [1.6, 0.4], [1.6, 1.2], [1.0, 0.8],
                                      [0.4, 1.2]]).resample(60)
    return shapes


SHAPES = _shapes()


def _queries(c: curves.Curve, rng: np.random.Generator) -> NDArray[np.float64]:
    """Random points near and far, the vertices themselves, points along each vertex's
    bisector outside and inside (both segments end there), and the bounds' centre."""
    xmin, ymin, xmax, ymax = c.bounds
    far = rng.uniform([xmin - 0.5, ymin - 0.5], [xmax + 0.5, ymax + 0.5], (300, 2))
    u = rng.uniform(0, c.length, 150)
    near = c.point(u) + rng.normal(0, 0.03, 150)[:, None] * c.normal(u)
    every = max(1, len(c.vertices) // 150)  # about 150 vertices of each shape
    v = c.vertices[::every]
    t = c.tangent(c.arc[:-1:every])
    normal = np.stack([-t[:, 1], t[:, 0]], axis=1)
    bisect = [v + s * normal for s in (-0.3, -0.01, 0.01, 0.2)]
    centre = np.array([[(xmin + xmax) / 2, (ymin + ymax) / 2]])
    return np.vstack([far, near, v, *bisect, centre])


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_global_search_equals_kd_tree_search(name: str) -> None:
    c = SHAPES[name]
    p = _queries(c, np.random.default_rng(len(name)))
    want_seg, want_t = oracle_global(c, p)
    seg, t = c._project_global(p)
    assert np.array_equal(seg, want_seg)
    assert np.array_equal(t, want_t)


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_tracking_falls_back_to_the_same_search(name: str) -> None:
    """A hinted projection whose window loses a point (a hint half the curve away) gives it
    the oracle's global answer, through `track` and through `project`."""
    c = SHAPES[name]
    p = _queries(c, np.random.default_rng(1 + len(name)))
    hint = np.mod(c.project(p).u + 0.5 * c.length, c.length)
    if len(c.vertices) > 2 * base._WINDOW + 1:
        seg, t, lost = base._local_search(p, hint, c.arc, c._vx, c._vy, c._sx, c._sy,
                                          c._seglen, c._inv_len2, c._vtan, c.length)
        assert lost.any()
        seg[lost], t[lost] = oracle_global(c, p[lost])
    else:  # too few vertices for a window: always global
        seg, t = oracle_global(c, p)
    want = c._projection(p, seg, t)
    u, dist, point, tangent = c.track(p, hint)
    got = c.project(p, hint=hint)
    for a, b in ((u, want.u), (dist, want.distance), (point, want.point),
                 (tangent, want.tangent), (got.u, want.u), (got.point, want.point),
                 (got.distance, want.distance), (got.tangent, want.tangent)):
        assert np.array_equal(a, b)
