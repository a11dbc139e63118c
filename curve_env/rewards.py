"""Rewards: named terms (each <= 0) times configured weights; a pure function of arrays."""

from __future__ import annotations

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
    adm = admitted.astype(np.float64)
    absd = np.abs(distance)
    shortfall = np.maximum(0.0, spacing - ring_gap.min(axis=1)) / spacing
    terms = {
        "distance": -adm * np.minimum(absd, 1.0) / DISTANCE_SCALE,
        "approach": -(1.0 - adm) * np.minimum(absd, APPROACH_CLIP),
        "spacing": -adm * has_ring * shortfall,
        "speed": -adm * np.abs(along_speed - desired_speed) / max_speed,
        "collision": -contacts.astype(np.float64),
        "message": -sent.astype(np.float64),
    }
    total = sum(getattr(weights, name) * terms[name] for name in TERMS)
    return total, terms
