"""Which curve each robot targets, and its projection onto that curve (compiled, per row)."""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray


def choose(chosen: NDArray[np.int64], n_curves: int, assigned: NDArray[np.int64],
           last: NDArray[np.int64], distance: NDArray[np.float64]) -> NDArray[np.int64]:
    """Target curve (n,) before this step's admission: the assigned curve, else the one the
    action chose (`chosen` (n,), valid if in [0, n_curves)), else the last target (`last` (n,),
    -1 none), else the nearest curve by |distance| (n, C) [m] (the first of equals)."""
    return _choose(chosen, n_curves, assigned, last, distance)


def on_target(target: NDArray[np.int64], u: NDArray, distance: NDArray, point: NDArray,
              tangent: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Each row's projection onto its `target` curve: u (n,) [m], distance (n,) [m], point
    (n, 2) [m], tangent (n, 2), from the projections onto every curve ((n, C), (n, C, 2))."""
    if u.shape[1] == 1:  # one curve: views
        return u[:, 0], distance[:, 0], point[:, 0], tangent[:, 0]
    return _on_target(target, u, distance, point, tangent)


@numba.njit(cache=True)
def _choose(chosen, n_curves, assigned, last, distance):  # pragma: no cover
    n = chosen.shape[0]
    out = np.empty(n, dtype=np.int64)
    for r in range(n):
        if assigned[r] >= 0:
            out[r] = assigned[r]
        elif 0 <= chosen[r] < n_curves:
            out[r] = chosen[r]
        elif last[r] >= 0:
            out[r] = last[r]
        else:
            best = 0
            for c in range(1, distance.shape[1]):
                if abs(distance[r, c]) < abs(distance[r, best]):
                    best = c
            out[r] = best
    return out


@numba.njit(cache=True)
def _on_target(target, u, distance, point, tangent):  # pragma: no cover
    n = target.shape[0]
    u_t = np.empty(n)
    d_t = np.empty(n)
    p_t = np.empty((n, 2))
    t_t = np.empty((n, 2))
    for r in range(n):
        c = target[r]
        u_t[r], d_t[r] = u[r, c], distance[r, c]
        p_t[r, 0], p_t[r, 1] = point[r, c, 0], point[r, c, 1]
        t_t[r, 0], t_t[r, 1] = tangent[r, c, 0], tangent[r, c, 1]
    return u_t, d_t, p_t, t_t
