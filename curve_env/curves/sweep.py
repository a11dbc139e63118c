"""Self-intersection of a closed polyline by a Shamos-Hoey sweep: O(M log M) comparisons, O(M)
memory, whatever the spacing of the vertices (the neighbour search in `validate` is faster on
evenly spaced curves but needs a bounded number of candidate pairs)."""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray


def first_crossing(v: NDArray[np.float64]) -> tuple[int, int] | None:
    """Two non-adjacent segments of the closed polyline `v` (M, 2) [m] that share a point
    (touching counts), as segment indices (i from v[i] to v[i + 1], j likewise), or None.

    `v` must already have no duplicate consecutive vertices and no fold-back (collinear adjacent
    segments pointing back), as `validate.check_closed_polyline` ensures before calling it.
    """
    m = len(v)
    w = np.roll(v, -1, axis=0)  # (M, 2) segment ends
    swap = (w[:, 0] < v[:, 0]) | ((w[:, 0] == v[:, 0]) & (w[:, 1] < v[:, 1]))
    left = np.where(swap[:, None], w, v)  # (M, 2) lexicographically smaller end
    right = np.where(swap[:, None], v, w)
    # Events: inserts (kind 0) before deletes (kind 1) at the same x, then by y.
    ex = np.concatenate([left[:, 0], right[:, 0]])
    ey = np.concatenate([left[:, 1], right[:, 1]])
    kind = np.repeat(np.array([0, 1]), m)
    order = np.lexsort((ey, kind, ex)).astype(np.int64)  # (2M,)
    i, j = _sweep(left, right, order, m)
    return None if i < 0 else (int(min(i, j)), int(max(i, j)))


@numba.njit(cache=True, inline="always")
def _orient(ax, ay, bx, by, cx, cy):  # pragma: no cover
    d = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    return (d > 0.0) - (d < 0.0)


@numba.njit(cache=True, inline="always")
def _adjacent(i, j, m):  # pragma: no cover
    d = abs(i - j)
    return d == 1 or d == m - 1


@numba.njit(cache=True)
def _touch(left, right, i, j):  # pragma: no cover
    """Whether segments i and j share a point (the orientation test of `segments_intersect`)."""
    ax, ay, bx, by = left[i, 0], left[i, 1], right[i, 0], right[i, 1]
    cx, cy, dx, dy = left[j, 0], left[j, 1], right[j, 0], right[j, 1]
    o1, o2 = _orient(ax, ay, bx, by, cx, cy), _orient(ax, ay, bx, by, dx, dy)
    o3, o4 = _orient(cx, cy, dx, dy, ax, ay), _orient(cx, cy, dx, dy, bx, by)
    if o1 == 0 and o2 == 0:
        return (
            min(ax, bx) <= max(cx, dx) and min(cx, dx) <= max(ax, bx)
            and min(ay, by) <= max(cy, dy) and min(cy, dy) <= max(ay, by)
        )
    return o1 * o2 <= 0 and o3 * o4 <= 0


@numba.njit(cache=True)
def _above(left, right, s, t):  # pragma: no cover
    """Whether segment s, inserted at its left end, goes above segment t of the status; -1 when
    that end lies on t and t is not s's neighbour on the ring (the two touch)."""
    px, py = left[s, 0], left[s, 1]
    o = _orient(left[t, 0], left[t, 1], right[t, 0], right[t, 1], px, py)
    if o != 0:
        return 1 if o > 0 else 0
    if py > right[t, 1] and py > left[t, 1]:  # beyond the top of a vertical t, on its line
        return 1
    m = left.shape[0]
    if not _adjacent(s, t, m):
        return -1
    if right[t, 0] == px and right[t, 1] == py:  # t ends where s starts: t leaves at this x
        return 1
    o = _orient(px, py, right[t, 0], right[t, 1], right[s, 0], right[s, 1])
    if o == 0:
        return -1
    return 1 if o > 0 else 0


_LEVELS = 24
"""skip-list levels: enough for 2^24 segments at one level per factor 2"""


@numba.njit(cache=True)
def _sweep(left, right, order, m):  # pragma: no cover
    """The status (segments crossing the sweep line, bottom to top) is a skip list over segment
    ids, node m its head: O(log M) expected per insert, O(1) to find neighbours and to delete.
    Node heights come from a fixed-seed generator, so the result does not depend on a seed."""
    nxt = np.full((_LEVELS, m + 1), -1, dtype=np.int64)  # next node up the status at each level
    prv = np.full((_LEVELS, m + 1), -1, dtype=np.int64)
    height = np.zeros(m + 1, dtype=np.int64)
    head = m
    height[head] = _LEVELS
    update = np.empty(_LEVELS, dtype=np.int64)
    state = np.uint64(0x9E3779B97F4A7C15)
    for e in order:
        s = e % m
        if e < m:  # insert s above every segment it is above
            node = head
            for lv in range(_LEVELS - 1, -1, -1):
                while nxt[lv, node] >= 0:
                    a = _above(left, right, s, nxt[lv, node])
                    if a < 0:
                        return s, nxt[lv, node]
                    if a == 0:
                        break
                    node = nxt[lv, node]
                update[lv] = node
            state ^= state << np.uint64(13)
            state ^= state >> np.uint64(7)
            state ^= state << np.uint64(17)
            h = 1
            bits = state
            while h < _LEVELS and bits & np.uint64(1):
                h += 1
                bits >>= np.uint64(1)
            height[s] = h
            for lv in range(h):
                p = update[lv]
                q = nxt[lv, p]
                nxt[lv, s], prv[lv, s] = q, p
                nxt[lv, p] = s
                if q >= 0:
                    prv[lv, q] = s
            for t in (prv[0, s], nxt[0, s]):
                if t >= 0 and t != head and not _adjacent(s, t, m) and _touch(left, right, s, t):
                    return s, t
        else:  # delete s; its two neighbours become adjacent in the status
            a, b = prv[0, s], nxt[0, s]
            if a != head and b >= 0 and not _adjacent(a, b, m) and _touch(left, right, a, b):
                return a, b
            for lv in range(height[s]):
                p, q = prv[lv, s], nxt[lv, s]
                nxt[lv, p] = q
                if q >= 0:
                    prv[lv, q] = p
    return -1, -1
