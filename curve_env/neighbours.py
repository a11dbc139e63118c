"""Neighbour search: k nearest robots within a radius, and ring neighbours along each curve."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree


def nearest(positions: NDArray, k: int, radius: float) -> tuple[NDArray, NDArray]:
    """The k nearest other robots of each robot within `radius` [m].

    positions: (n, 2) [m]. Returns (index (n, k) int, -1 where absent; distance (n, k) [m],
    inf where absent), nearest first. Uses a KD-tree: O(n log n), never all pairs.
    """
    n = positions.shape[0]
    if n <= 1:
        return np.full((n, k), -1, dtype=np.int64), np.full((n, k), np.inf)
    kk = min(k + 1, n)
    dist, idx = cKDTree(positions).query(positions, k=kk, distance_upper_bound=radius)
    dist = dist.reshape(n, kk)[:, 1:]  # column 0 is the robot itself (distance 0, ties by index)
    idx = idx.reshape(n, kk)[:, 1:].astype(np.int64)
    absent = ~np.isfinite(dist)
    idx[absent] = -1
    out_i = np.full((n, k), -1, dtype=np.int64)
    out_d = np.full((n, k), np.inf)
    out_i[:, : kk - 1] = idx
    out_d[:, : kk - 1] = dist
    return out_i, out_d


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
    n = target.shape[0]
    ahead = np.full(n, -1, dtype=np.int64)
    behind = np.full(n, -1, dtype=np.int64)
    gap_a = lengths[target].astype(np.float64) if n else np.zeros(0)
    gap_b = gap_a.copy()
    rows = np.arange(n)
    for c in np.unique(target):
        length = lengths[c]
        members = rows[(target == c) & admitted]
        if members.size == 0:
            continue
        order = members[np.argsort(u[members], kind="stable")]
        ring_u = u[order]
        seekers = rows[target == c]
        # position of each seeker in the sorted ring; a member skips itself
        pos_right = np.searchsorted(ring_u, u[seekers], side="right")
        pos_left = np.searchsorted(ring_u, u[seekers], side="left")
        is_member = admitted[seekers]
        m = order.size
        a_idx = pos_right % m
        b_idx = np.where(is_member, pos_left - 1, pos_right - 1) % m
        a_rows, b_rows = order[a_idx], order[b_idx]
        ga = np.mod(u[a_rows] - u[seekers], length)
        gb = np.mod(u[seekers] - u[b_rows], length)
        alone = is_member & (m == 1)
        ga = np.where(alone, length, ga)
        gb = np.where(alone, length, gb)
        ahead[seekers] = np.where(alone, -1, a_rows)
        behind[seekers] = np.where(alone, -1, b_rows)
        gap_a[seekers] = ga
        gap_b[seekers] = gb
    return Ring(ahead=ahead, behind=behind, gap_ahead=gap_a, gap_behind=gap_b)
