"""curve_env.neighbours: the ring order is the stable order of u (numpy's, NaN last), for small
rings (sorted by insertion) and large ones (numpy's stable argsort) alike; the nearest robots of
each group are the oracle's, for small groups (every pair) and large ones (the grid) alike."""

from __future__ import annotations

import numpy as np

from curve_env import neighbours


def ring_oracle(target, u, admitted, lengths):
    """The ring spelled with numpy: members by a stable argsort of u, neighbours by bisection."""
    n = target.size
    ahead, behind = np.full(n, -1), np.full(n, -1)
    gaps = np.repeat(lengths[target][:, None], 2, axis=1)
    for c, length in enumerate(lengths):
        members = np.flatnonzero((target == c) & admitted)
        order = members[np.argsort(u[members], kind="stable")]
        m = order.size
        for r in np.flatnonzero(target == c):
            if m == 0 or (admitted[r] and m == 1):
                continue
            right = np.searchsorted(u[order], u[r], side="right")
            left = np.searchsorted(u[order], u[r], side="left") if admitted[r] else right
            ahead[r], behind[r] = order[right % m], order[(left - 1) % m]
            gaps[r] = (u[ahead[r]] - u[r]) % length, (u[r] - u[behind[r]]) % length
    return ahead, behind, gaps


def test_ring_order_is_the_stable_order_of_u_for_small_and_large_rings():
    rng = np.random.default_rng(5)
    sizes = (1, 2, 5, neighbours._INSERTION_SORT, neighbours._INSERTION_SORT + 1, 120)
    for trial in range(300):
        n = int(sizes[trial % len(sizes)])
        lengths = rng.uniform(1.0, 5.0, rng.integers(1, 4))
        target = rng.integers(0, lengths.size, n)
        if trial % 3 == 0:  # many equal arc lengths: ties keep row order
            u = rng.choice(rng.uniform(0.0, 1.0, 4), n)
        else:
            u = rng.uniform(0.0, 1.0, n) * lengths[target]
        if trial % 5 == 0:
            u[rng.integers(0, n, 2)] = np.nan
        admitted = rng.random(n) < 0.8
        got = neighbours.ring(target, u, admitted, lengths)
        ahead, behind, gaps = ring_oracle(target, u, admitted, lengths)
        assert np.array_equal(got.ahead, ahead) and np.array_equal(got.behind, behind)
        assert np.array_equal(got.gap_ahead, gaps[:, 0], equal_nan=True)
        assert np.array_equal(got.gap_behind, gaps[:, 1], equal_nan=True)


def nearest_oracle(p, k, radius):
    """The k nearest others of each row of p (n, 2) strictly within `radius`, by (squared
    distance, index), spelled with numpy; (n, k) indices, -1 where absent."""
    n = p.shape[0]
    out = np.full((n, k), -1, dtype=np.int64)
    for i in range(n):
        d = p - p[i]
        d2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
        near = np.flatnonzero((d2 < radius * radius) & (np.arange(n) != i))
        near = near[np.lexsort((near, d2[near]))][:k]
        out[i, :near.size] = near
    return out


def test_nearest_grouped_is_the_oracle_for_small_and_large_groups():
    rng = np.random.default_rng(11)
    sizes = (0, 1, 2, 7, neighbours._DIRECT, neighbours._DIRECT + 1, 90)
    for trial in range(40):
        groups = rng.choice(sizes, 4)
        p = rng.uniform(0.0, 2.0, (int(groups.sum()), 2))
        if trial % 2:  # positions on a coarse lattice: many equal distances, ties by index
            p = np.round(p * 4) / 4
        starts = np.concatenate(([0], np.cumsum(groups))).astype(np.int64)
        k, radius = int(rng.integers(1, 8)), float(rng.uniform(0.2, 1.5))
        got = neighbours.nearest_grouped(p, starts, k, radius)
        for g in range(groups.size):
            a, b = starts[g], starts[g + 1]
            want = nearest_oracle(p[a:b], k, radius)
            assert np.array_equal(got[a:b], np.where(want >= 0, want + a, -1))
            assert np.array_equal(neighbours.nearest(p[a:b], k, radius)[0], want)
