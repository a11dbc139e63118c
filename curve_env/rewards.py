"""Rewards: named terms (each <= 0) times configured weights; a pure function of arrays."""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from curve_env.config import RewardWeights

TERMS = ("distance", "approach", "spacing", "speed", "collision", "message")
DISTANCE_SCALE = 0.1
"""distance [m] at which the distance term reaches -1"""
APPROACH_CLIP = 2.0
"""largest distance [m] the approach term counts"""


def compute(
    weights: RewardWeights,
    admitted: NDArray[np.bool_],
    distance: NDArray,
    spacing: NDArray,
    ring_gap: NDArray,
    has_ring: NDArray[np.bool_],
    along_speed: NDArray,
    desired_speed: NDArray,
    max_speed: float,
    contacts: NDArray,
    sent: NDArray,
) -> tuple[NDArray, dict[str, NDArray]]:
    """Per-robot reward (n,) and its terms {name: (n,)}.

    admitted (n,): robot admitted to its target curve; distance (n,) signed distance to it [m];
    spacing (n,) u_d [m]; ring_gap (n, 2) gaps ahead/behind [m]; has_ring (n,) another admitted
    robot on that curve; along_speed (n,) velocity along the tangent [m/s]; desired_speed (n,)
    [m/s]; contacts (n,) contacts this step; sent (n,) messages sent this step.
    """
    weights_arr = weight_array(weights)
    gap = np.asarray(ring_gap, dtype=np.float64)
    total, rows = _compute(
        weights_arr, np.asarray(admitted, dtype=np.bool_), np.asarray(distance, dtype=np.float64),
        np.asarray(spacing, dtype=np.float64), gap[:, 0].copy(), gap[:, 1].copy(),
        np.asarray(has_ring, dtype=np.bool_), np.asarray(along_speed, dtype=np.float64),
        np.asarray(desired_speed, dtype=np.float64), float(max_speed),
        np.asarray(contacts, dtype=np.float64), np.asarray(sent, dtype=np.float64),
    )
    return total, dict(zip(TERMS, rows))


def compute_rows(weights: NDArray[np.float64], admitted: NDArray[np.bool_], distance: NDArray,
                 spacing: NDArray, ring_gap: NDArray, has_ring: NDArray[np.bool_],
                 along_speed: NDArray, desired_speed: NDArray, max_speed: float,
                 contacts: NDArray, sent: NDArray) -> tuple[NDArray, NDArray]:
    """`compute` for the env's own float64 arrays, `weights` (len(TERMS),) in TERMS order:
    total (n,) and terms (len(TERMS), n)."""
    return _compute(weights, admitted, distance, spacing, ring_gap[:, 0], ring_gap[:, 1],
                    has_ring, along_speed, desired_speed, max_speed, contacts, sent)


def weight_array(weights: RewardWeights) -> NDArray[np.float64]:
    """The weights in TERMS order."""
    return np.array([getattr(weights, name) for name in TERMS], dtype=np.float64)


@numba.njit(cache=True)
def _compute(weights, admitted, distance, spacing, gap_ahead, gap_behind, has_ring, along_speed,
             desired_speed, max_speed, contacts, sent):  # pragma: no cover
    """Total (n,) and terms (len(TERMS), n) in TERMS order, each operation as in numpy form:
    distance -adm min(|d|, 1) / DISTANCE_SCALE, approach -(1 - adm) min(|d|, APPROACH_CLIP),
    spacing -adm has_ring max(0, u_d - min gap) / u_d, speed -adm |v - v_d| / v_max,
    collision -contacts, message -sent; total = sum of weight * term in TERMS order."""
    n = distance.shape[0]
    terms = np.empty((6, n))
    total = np.empty(n)
    for r in range(n):
        adm = 1.0 if admitted[r] else 0.0
        absd = abs(distance[r])
        shortfall = max(0.0, spacing[r] - min(gap_ahead[r], gap_behind[r])) / spacing[r]
        terms[0, r] = -adm * min(absd, 1.0) / DISTANCE_SCALE
        terms[1, r] = -(1.0 - adm) * min(absd, APPROACH_CLIP)
        terms[2, r] = -adm * (1.0 if has_ring[r] else 0.0) * shortfall
        terms[3, r] = -adm * abs(along_speed[r] - desired_speed[r]) / max_speed
        terms[4, r] = -contacts[r]
        terms[5, r] = -sent[r]
        acc = 0.0
        for t in range(6):
            acc += weights[t] * terms[t, r]
        total[r] = acc
    return total, terms
