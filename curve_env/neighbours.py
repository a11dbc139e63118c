"""Neighbour search: k nearest robots within a radius, and ring neighbours along each curve."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray


def nearest(positions: NDArray, k: int, radius: float) -> tuple[NDArray, NDArray]:
    """The k nearest other robots of each robot within `radius` [m].

    positions: (n, 2) [m]. Returns (index (n, k) int, -1 where absent; distance (n, k) [m],
    inf where absent), nearest first (equal distances by index). Uses a uniform grid (the cell
    from the robots' density) searched ring by ring outwards: O(n) for a bounded density.
    """
    p = np.ascontiguousarray(positions, dtype=np.float64)
    n = p.shape[0]
    if n <= 1:
        return np.full((n, k), -1, dtype=np.int64), np.full((n, k), np.inf)
    return _grid_nearest(p, int(k), float(radius))


_MAX_CELLS_PER_SIDE = 256
"""the grid's cells grow beyond the robots' density (`_PER_CELL`) where more would be needed
along one side"""


@numba.njit(cache=True, inline="always")
def insert_nearest(best, out, r, found, d2, j):  # pragma: no cover
    """Insert candidate j at squared distance d2 into row r's sorted (d2, index) list of the k
    best so far (`best` (., k) squared distances, `out` (., k) indices, `found` entries used);
    returns the new count. Equal distances go by index, so the list is the k smallest in that
    order whatever the order the candidates come in. (Returning early for a candidate that is
    not among them lets numba drop the reference counts of `best` and `out` around each
    inlined call: four atomic calls per candidate before.)"""
    k = out.shape[1]
    q = min(found, k)
    while q > 0 and (best[r, q - 1] > d2 or (best[r, q - 1] == d2 and out[r, q - 1] > j)):
        if q < k:
            best[r, q] = best[r, q - 1]
            out[r, q] = out[r, q - 1]
        q -= 1
    if q == k:  # not among the k best
        return found
    best[r, q] = d2
    out[r, q] = j
    return min(found + 1, k)


@numba.njit(cache=True)
def _grid_nearest(p, k, radius):  # pragma: no cover
    n = p.shape[0]
    out_i = np.full((n, k), -1, dtype=np.int64)
    out_d = np.full((n, k), np.inf)
    _grid_into(p, radius, out_i, out_d, 0, np.empty((n, k)), np.empty((3, n), dtype=np.int64),
               np.empty(0, dtype=np.int64))
    return out_i, out_d


_PER_CELL = 1.5
"""robots per grid cell on average over their bounding box (the cell side [m] follows from their
density, with at most `_MAX_CELLS_PER_SIDE` cells along a side, whatever the radius): a robot's
search grows ring by ring of cells from its own, so it reads its k nearest and about a ring more"""


@numba.njit(cache=True)
def _grid_into(p, radius, out_i, out_d, offset, best, per_row, cells):  # pragma: no cover
    """The k nearest of each of the n robots `p` (n, 2) into `out_i` (n, k), filled with -1,
    as indices plus `offset`, and their distances into `out_d` (n, k), filled with inf, unless
    it has no rows. Scratch: `best` (>= n, k), `per_row` (3, >= n) int64 and `cells` (int64,
    any size); returns `cells`, reallocated if the grid needed more.

    Each robot reads the Chebyshev rings of cells around its own, outwards: of each ring the
    sides (the rows below and above, the columns left and right) that may hold a robot
    strictly within `radius` and, once k are found, at a squared distance <= the k-th best;
    it stops at the first ring with none. So the k smallest (d2, index) whatever the cell."""
    n, k = p.shape[0], out_i.shape[1]
    if k == 0:
        return cells
    r2 = radius * radius  # a neighbour is strictly closer than radius (as cKDTree's bound)
    x0, y0, x1, y1 = p[0, 0], p[0, 1], p[0, 0], p[0, 1]
    for i in range(n):
        x0, x1 = min(x0, p[i, 0]), max(x1, p[i, 0])
        y0, y1 = min(y0, p[i, 1]), max(y1, p[i, 1])
    cell = max(math.sqrt((x1 - x0) * (y1 - y0) * _PER_CELL / n),
               max(x1 - x0, y1 - y0) / _MAX_CELLS_PER_SIDE, 1e-12)
    # what the sides' distance bounds give up for the rounding of cells and of d2 [m]
    slack = 1e-9 * (1.0 + max(abs(x0), abs(x1), abs(y0), abs(y1)))
    nx, ny = int((x1 - x0) / cell) + 1, int((y1 - y0) / cell) + 1
    cx, cy, members = per_row[0], per_row[1], per_row[2]
    if cells.shape[0] < 2 * (nx * ny + 1):
        cells = np.empty(2 * (nx * ny + 1), dtype=np.int64)
    start = cells[:nx * ny + 1]
    fill = cells[nx * ny + 1:2 * (nx * ny + 1)]
    start[:] = 0
    for i in range(n):
        cx[i] = min(int((p[i, 0] - x0) / cell), nx - 1)
        cy[i] = min(int((p[i, 1] - y0) / cell), ny - 1)
        start[cy[i] * nx + cx[i] + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill[:nx * ny] = start[:-1]
    for i in range(n):  # ascending index within each cell
        c = cy[i] * nx + cx[i]
        members[fill[c]] = i
        fill[c] += 1
    for i in range(n):
        found = 0
        gx, gy = cx[i], cy[i]
        fx, fy = (p[i, 0] - x0) / cell - gx, (p[i, 1] - y0) / cell - gy  # within its cell
        for ring in range(max(gx, nx - 1 - gx, gy, ny - 1 - gy) + 1):
            limit = best[i, k - 1] if found == k else r2  # what a robot's d2 must be under
            # the ring's four sides that may hold one: each side's distance is more than this
            left = gx - ring >= 0 and _within((ring - 1 + fx) * cell - slack, limit)
            right = gx + ring < nx and _within((ring - fx) * cell - slack, limit)
            below = gy - ring >= 0 and _within((ring - 1 + fy) * cell - slack, limit)
            above = gy + ring < ny and _within((ring - fy) * cell - slack, limit)
            if not (left or right or below or above):
                break  # nor can any later ring
            lo, hi = max(gx - ring, 0), min(gx + ring, nx - 1)
            for row in range(max(gy - ring, 0), min(gy + ring, ny - 1) + 1):
                whole = row == gy - ring or row == gy + ring  # a row of the ring, corners too
                if whole and not ((row == gy - ring and below) or (row == gy + ring and above)):
                    continue
                for piece in range(1 if whole else 2):  # else its left and right cells
                    if whole:
                        a, b = lo, hi
                    elif piece == 0:
                        if not left:
                            continue
                        a = b = lo
                    else:
                        if not right:
                            continue
                        a = b = hi
                    for m in range(start[row * nx + a], start[row * nx + b + 1]):
                        j = members[m]
                        if j == i:
                            continue
                        dx, dy = p[j, 0] - p[i, 0], p[j, 1] - p[i, 1]
                        d2 = dx * dx + dy * dy
                        if d2 < r2:
                            found = insert_nearest(best, out_i, i, found, d2, j + offset)
        if out_d.shape[0]:
            for q in range(found):
                out_d[i, q] = math.sqrt(best[i, q])
    return cells


@numba.njit(cache=True, inline="always")
def _within(bound, limit):  # pragma: no cover
    """Whether a robot more than `bound` [m] away may have a squared distance under `limit`."""
    return bound <= 0.0 or bound * bound < limit


@dataclass(frozen=True)
class Ring:
    """Ring neighbours of each robot along its target curve, among that curve's admitted robots."""

    ahead: NDArray[np.int64]  # (n,) row of the admitted robot ahead, -1 if none
    behind: NDArray[np.int64]  # (n,) row of the admitted robot behind, -1 if none
    gap_ahead: NDArray[np.float64]  # (n,) arc length to it [m], L if none
    gap_behind: NDArray[np.float64]  # (n,) [m], L if none


def ring(
    target: NDArray[np.int64],
    u: NDArray[np.float64],
    admitted: NDArray[np.bool_],
    lengths: NDArray[np.float64],
) -> Ring:
    """Ring neighbours for robots whose target curve is `target` (n,) at arc length `u` (n,) [m].

    Only robots admitted to a curve form its ring; a robot that is not admitted gets the
    admitted robots around its own u*. `lengths` (C,) holds each curve's length L [m].
    """
    target = np.asarray(target, dtype=np.int64)
    lengths = np.asarray(lengths, dtype=np.float64)
    if target.size and (target.min() < 0 or target.max() >= lengths.size):
        raise ValueError(f"target curves must be in [0, {lengths.size}), got {target.tolist()}")
    ahead, behind, gap_a, gap_b = _ring(target, np.asarray(u, dtype=np.float64),
                                        np.asarray(admitted, dtype=np.bool_), lengths)
    return Ring(ahead=ahead, behind=behind, gap_ahead=gap_a, gap_behind=gap_b)


def ring_rows(target: NDArray[np.int64], u: NDArray[np.float64], admitted: NDArray[np.bool_],
              lengths: NDArray[np.float64], uid: NDArray[np.int64]
              ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """`ring` for the env's own arrays (targets known valid): (uid of the robot ahead and
    behind (n, 2), -1 none; gaps (n, 2) [m], L if none), `uid` (n,) naming each row."""
    return _ring_uid(target, u, admitted, lengths, uid)


@numba.njit(cache=True)
def _ring_uid(target, u, admitted, lengths, uid):  # pragma: no cover
    n = target.shape[0]
    ring_uid = np.empty((n, 2), dtype=np.int64)
    ring_gap = np.empty((n, 2))
    _ring_uid_into(target, u, admitted, lengths, uid, np.empty(n, dtype=np.int64),
                   np.empty(n, dtype=np.int64), ring_uid, ring_gap, np.empty(n, dtype=np.int64),
                   np.empty(n))
    return ring_uid, ring_gap


@numba.njit(cache=True, inline="always")
def _ring_uid_into(target, u, admitted, lengths, uid, ahead, behind, ring_uid, ring_gap,
                   order, ring_u):  # pragma: no cover
    """`_ring_uid` into `ring_uid`, `ring_gap` (n, 2), scratch `ahead`, `behind`, `order`
    (int64) and `ring_u` (float64), each (>= n,)."""
    n = target.shape[0]
    _ring_into(target, u, admitted, lengths, ahead, behind, ring_gap, order, ring_u)
    for r in range(n):
        ring_uid[r, 0] = uid[ahead[r]] if ahead[r] >= 0 else -1
        ring_uid[r, 1] = uid[behind[r]] if behind[r] >= 0 else -1


@numba.njit(cache=True)
def _ring(target, u, admitted, lengths):  # pragma: no cover
    n = target.shape[0]
    ahead = np.empty(n, dtype=np.int64)
    behind = np.empty(n, dtype=np.int64)
    gaps = np.empty((n, 2))
    _ring_into(target, u, admitted, lengths, ahead, behind, gaps, np.empty(n, dtype=np.int64),
               np.empty(n))
    return ahead, behind, gaps[:, 0].copy(), gaps[:, 1].copy()


@numba.njit(cache=True, inline="always")
def _ring_into(target, u, admitted, lengths, ahead, behind, gaps, order,
               ring_u):  # pragma: no cover
    """Per curve: its admitted robots sorted by u (stable), each robot with that target finds
    the members after and before its u (a member skips itself); gaps mod L. Rows (n,) into
    `ahead`, `behind` (>= n,) and `gaps` (>= n, 2) (ahead, behind); scratch `order` (int64)
    and `ring_u` (float64) (>= n,): the members' rows and u in ring order."""
    n = target.shape[0]
    for r in range(n):
        ahead[r] = behind[r] = -1
        gaps[r, 0] = gaps[r, 1] = lengths[target[r]]
    for c in range(lengths.shape[0]):
        m = _sorted_members(target, u, admitted, c, order, ring_u)
        if m == 0:
            continue
        members_u = ring_u[:m]
        length = lengths[c]
        for r in range(n):
            if target[r] != c:
                continue
            if admitted[r] and m == 1:
                continue  # alone on its ring: no neighbours, gaps L
            right = np.searchsorted(members_u, u[r], side="right")
            left = np.searchsorted(members_u, u[r], side="left") if admitted[r] else right
            a_row = order[right % m]
            b_row = order[(left - 1) % m]
            ahead[r], behind[r] = a_row, b_row
            gaps[r, 0] = (u[a_row] - u[r]) % length
            gaps[r, 1] = (u[r] - u[b_row]) % length


_INSERTION_SORT = 32
"""rings of at most this many members are sorted by insertion (no allocation), larger ones by
numpy's stable argsort: both give the one stable order"""


@numba.njit(cache=True, inline="always")
def _sorted_members(target, u, admitted, c, order, ring_u):  # pragma: no cover
    """The rows of the robots admitted to curve c sorted by u, stably (numpy's order: NaN
    last), into `order` and their u into `ring_u`; returns how many."""
    m = 0
    for r in range(target.shape[0]):
        if target[r] == c and admitted[r]:
            order[m], ring_u[m] = r, u[r]
            m += 1
    if m > _INSERTION_SORT:
        rows = order[:m][np.argsort(ring_u[:m], kind="mergesort")]
        for q in range(m):
            order[q], ring_u[q] = rows[q], u[rows[q]]
        return m
    for i in range(1, m):
        x, row = ring_u[i], order[i]
        q = i
        while q > 0 and (x < ring_u[q - 1]
                         or (math.isnan(ring_u[q - 1]) and not math.isnan(x))):
            ring_u[q], order[q] = ring_u[q - 1], order[q - 1]
            q -= 1
        ring_u[q], order[q] = x, row
    return m


def nearest_grouped(positions: NDArray[np.float64], starts: NDArray[np.int64], k: int,
                    radius: float) -> NDArray[np.int64]:
    """`nearest` within each group of rows (an arena): group g is rows starts[g]:starts[g + 1]
    of `positions` (n, 2) [m] (float64, C-contiguous), `starts` (G + 1,) ascending. Returns
    the neighbours' rows (n, k) (indices into all n rows, -1 where absent), each group's rows
    exactly those `nearest` gives it alone: no robot sees another group's."""
    out = np.empty((positions.shape[0], int(k)), dtype=np.int64)  # a kernel's own costs boxing
    _grouped_nearest(positions, starts, int(k), float(radius), out)
    return out


_DIRECT = 32
"""groups of at most this many robots compare every pair once (building a grid costs more than
it saves there); larger ones search the grid: the same neighbours either way"""


@numba.njit(cache=True)
def _grouped_nearest(p, starts, k, radius, out):  # pragma: no cover
    """Each group straight into its rows of `out` (n, k) (-1 where absent), by `_pairs_into`
    or (more than `_DIRECT` robots) `_grid_into`, one set of scratch arrays for all groups."""
    out[:] = -1
    width = 0
    for g in range(starts.shape[0] - 1):
        width = max(width, starts[g + 1] - starts[g])
    best = np.empty((width, k))
    found = np.empty(width, dtype=np.int64)
    per_row = np.empty((3, width), dtype=np.int64)
    cells = np.empty(0, dtype=np.int64)
    no_distances = np.empty((0, k))
    for g in range(starts.shape[0] - 1):
        a, b = starts[g], starts[g + 1]
        if b - a <= 1:
            continue
        if b - a <= _DIRECT:
            _pairs_into(p[a:b], radius, out[a:b], a, best, found)
        else:
            cells = _grid_into(p[a:b], radius, out[a:b], no_distances, a, best, per_row, cells)


@numba.njit(cache=True)
def _pairs_into(p, radius, out_i, offset, best, found):  # pragma: no cover
    """`_grid_into` without distances by comparing every pair i < j once (its squared
    distance is the same bit for bit both ways: p[i] - p[j] is -(p[j] - p[i])) and offering
    each to the other's list. Scratch: `best` (>= n, k), `found` (>= n,) int64."""
    n = p.shape[0]
    r2 = radius * radius  # strictly closer than radius, as in `_grid_into`
    for i in range(n):
        found[i] = 0
    for i in range(n):
        for j in range(i + 1, n):
            dx, dy = p[j, 0] - p[i, 0], p[j, 1] - p[i, 1]
            d2 = dx * dx + dy * dy
            if not d2 < r2:
                continue
            found[i] = insert_nearest(best, out_i, i, found[i], d2, j + offset)
            found[j] = insert_nearest(best, out_i, j, found[j], d2, i + offset)


def ring_rows_grouped(target: NDArray[np.int64], u: NDArray[np.float64],
                      admitted: NDArray[np.bool_], lengths: NDArray[np.float64],
                      uid: NDArray[np.int64], starts: NDArray[np.int64]
                      ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """`ring_rows` within each group of rows (an arena, rows starts[g]:starts[g + 1]): rings
    are made of one group's robots only, `target` (n,) indexes the group's curves `lengths`
    (C,) [m], `uid` (n,) names each row within its group."""
    n = target.shape[0]  # the outputs made here: a kernel's own arrays cost boxing
    ring_uid, ring_gap = np.empty((n, 2), dtype=np.int64), np.empty((n, 2))
    _grouped_ring(target, u, admitted, lengths, uid, starts, ring_uid, ring_gap)
    return ring_uid, ring_gap


@numba.njit(cache=True)
def _grouped_ring(target, u, admitted, lengths, uid, starts, ring_uid,
                  ring_gap):  # pragma: no cover
    """Each group through `_ring_uid_into` straight into its rows of `ring_uid`, `ring_gap`
    (n, 2), one set of scratch arrays for all groups. The ring kernels are inlined: a call per
    group and curve paid an atomic reference count per array in and out (~30 % of this kernel
    at 10 robots)."""
    n = target.shape[0]
    ahead = np.empty(n, dtype=np.int64)
    behind = np.empty(n, dtype=np.int64)
    order = np.empty(n, dtype=np.int64)
    ring_u = np.empty(n)
    for g in range(starts.shape[0] - 1):
        a, b = starts[g], starts[g + 1]
        if b > a:
            _ring_uid_into(target[a:b], u[a:b], admitted[a:b], lengths, uid[a:b], ahead, behind,
                           ring_uid[a:b], ring_gap[a:b], order, ring_u)
