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


def nearest_distances_oracle(p, want, radius):
    """The oracle's distances [m] (n, k) to the rows `want` (n, k) (-1 absent: inf)."""
    d = p[np.maximum(want, 0)] - p[:, None, :]
    return np.where(want >= 0, np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]), np.inf)


def adversarial_layouts(n, rng):
    """(name, positions (n, 2) [m], k, radius [m]) the grid's stop rule could get wrong: equal
    distances, distances of exactly the radius, equal positions, a far-spread bounding box,
    radii far below and above the spacing. Rows shuffled: ties by index are not by place."""
    side = int(np.ceil(np.sqrt(n)))
    lattice = np.stack(np.divmod(np.arange(n), side), axis=1)[:, ::-1] * 0.125
    cluster = rng.uniform(0.0, 0.05, (n, 2))
    cluster[rng.choice(n, max(1, n // 10), replace=False)] += rng.uniform(50.0, 100.0, 2)
    alone = rng.uniform(0.0, 0.3, (n, 2))
    alone[rng.integers(n)] = (5.0, -3.0)
    dense = rng.uniform(0.0, 2.0 * np.sqrt(n / 100.0), (n, 2))
    layouts = [
        ("lattice", lattice, 6, 0.3),  # 8 at 0.125 or 0.177 m, 4 more at 0.25 m: ties
        ("lattice radius 2 cells", lattice, 12, 0.25),  # the 0.25 m ones exactly on the radius
        ("lattice radius apart", lattice, 6, 0.125),  # every neighbour exactly on it: none
        ("lattice far off", lattice + (1.0e3, -2.0e3), 6, 0.3),
        ("duplicates", rng.choice(4, (n, 2)) * 0.1, 6, 0.5),
        ("duplicates radius 0.1", rng.choice(4, (n, 2)) * 0.1, 6, 0.1),
        ("cluster and outliers", cluster, 6, 0.5),
        ("one alone", alone, 6, 0.5),
        ("k beyond those in reach", dense, 40, 0.3),
        ("radius 1e-6", np.repeat(dense[:(n + 1) // 2], 2, axis=0)[:n]
         + rng.integers(0, 3, (n, 2)) * 5e-7, 6, 1e-6),  # pairs 0 to 1.4e-6 m apart
        ("radius 10 m", dense, 6, 10.0),
        ("env density", dense, 6, 0.5),
        ("line", np.stack((np.sort(dense[:, 0]), np.zeros(n)), axis=1), 3, 0.5),
    ]
    for name, p, k, radius in layouts:
        yield name, np.ascontiguousarray(p[rng.permutation(n)]), k, radius


def test_the_grid_is_the_oracle_bit_for_bit_on_adversarial_layouts():
    rng = np.random.default_rng(12)
    for n in (neighbours._DIRECT + 1, 100, 1000):
        for name, p, k, radius in adversarial_layouts(n, rng):
            want = nearest_oracle(p, k, radius)
            got_i, got_d = neighbours.nearest(p, k, radius)
            assert np.array_equal(got_i, want), (n, name)
            assert np.array_equal(got_d, nearest_distances_oracle(p, want, radius)), (n, name)
            cuts = np.unique([0, *range(n // 2, n - neighbours._DIRECT, 400), n])  # > 32 each
            got = neighbours.nearest_grouped(p, cuts, k, radius)
            for g in range(cuts.size - 1):
                a, b = cuts[g], cuts[g + 1]
                sub = nearest_oracle(p[a:b], k, radius)
                assert np.array_equal(got[a:b], np.where(sub >= 0, sub + a, -1)), (n, name, a)


def test_the_grid_finds_an_equal_distance_exactly_on_a_sides_bound():
    """Robot 2 is 0.3125 m from robots 0 and 1 (exact in binary); robot 1 is in the next
    ring, robot 0 two rings out, just on the bound of that ring's right side. The grid's cell
    is chosen (n, box) to be 0.25 m exactly, so the tie is exact: only a strict comparison
    with some slack finds robot 0, the lower index, as robot 2's nearest."""
    cell, box = 0.25, 2.0
    n = int(box * box * neighbours._PER_CELL / cell**2)
    assert np.sqrt(box * box * neighbours._PER_CELL / n) == cell
    robot = np.array([1.1875, 1.0])  # 3/4 into its cell along x, on its lower edge
    near = [robot + (0.3125, 0.0), robot + (0.1875, 0.25), robot]
    g = np.linspace(0.0, box, 11)
    far = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    far = far[np.hypot(*(far - robot).T) > 0.6]
    p = np.concatenate((near, far[[0, -1]], far[1:n - 4]))  # the box's corners (0, 0), (2, 2)
    assert p.shape[0] == n and (p.min(0) == 0.0).all() and (p.max(0) == box).all()
    for k in (1, 2, 6):
        want = nearest_oracle(p, k, 0.5)
        assert want[2, 0] == 0
        assert np.array_equal(neighbours.nearest(p, k, 0.5)[0], want)
        assert np.array_equal(neighbours.nearest_grouped(p, np.array([0, n]), k, 0.5), want)
