"""Observations: a pure function from per-robot arrays to the (n, D) float32 observation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from curve_env.spaces import ObsLayout


@dataclass(frozen=True)
class ObsInputs:
    """Everything one step's observations are made of; rows are the alive robots."""

    uid: NDArray[np.int64]  # (n,) slot index of each row
    position: NDArray  # (n, 2) [m]
    heading: NDArray  # (n,) [rad]
    velocity: NDArray  # (n, 2) world frame [m/s]
    angular_velocity: NDArray  # (n,) [rad/s]
    target: NDArray[np.int64]  # (n,) target curve
    assigned: NDArray[np.int64]  # (n,) admitted curve, -1 none
    distance: NDArray  # (n,) signed distance to the target curve [m]
    point: NDArray  # (n, 2) closest point on the target curve [m]
    tangent: NDArray  # (n, 2) unit tangent there
    curvature: NDArray  # (n,) [1/m]
    desired_speed: NDArray  # (n,) [m/s]
    spacing: NDArray  # (n,) u_d of the target curve [m]
    ring_gap: NDArray  # (n, 2) ahead, behind [m]
    ring_uid: NDArray[np.int64]  # (n, 2) -1 none
    preview: NDArray  # (n, P, 2) world points [m]
    neighbour_rows: NDArray[np.int64]  # (n, K) rows of the nearest robots, -1 none
    curve_distance: NDArray  # (n, C) signed distance to every curve [m]
    curve_point: NDArray  # (n, C, 2) closest point of every curve [m]
    refused: NDArray[np.bool_]  # (n, C)
    inbox: NDArray[np.float32]  # (n, B, 7)


def to_robot_frame(vectors: NDArray, heading: NDArray) -> NDArray:
    """Rotate world-frame vectors (n, ..., 2) into each robot's frame (x forward, y left)."""
    c, s = np.cos(heading), np.sin(heading)
    shape = (-1,) + (1,) * (vectors.ndim - 2)
    c, s = c.reshape(shape), s.reshape(shape)
    x, y = vectors[..., 0], vectors[..., 1]
    return np.stack((c * x + s * y, -s * x + c * y), axis=-1)


def build(inp: ObsInputs, layout: ObsLayout) -> NDArray[np.float32]:
    """(n, D) observations, clipped to the layout's finite bounds."""
    n = inp.uid.shape[0]
    obs = np.zeros((n, layout.size), dtype=np.float64)
    if n == 0:
        return obs.astype(np.float32)
    h = inp.heading
    obs[:, layout["velocity"]] = to_robot_frame(inp.velocity, h)
    obs[:, layout["angular_velocity"]] = inp.angular_velocity[:, None]
    obs[:, layout["curve_distance"]] = inp.distance[:, None]
    obs[:, layout["curve_point"]] = to_robot_frame(inp.point - inp.position, h)
    obs[:, layout["curve_tangent"]] = to_robot_frame(inp.tangent, h)
    obs[:, layout["curve_curvature"]] = inp.curvature[:, None]
    obs[:, layout["desired_speed"]] = inp.desired_speed[:, None]
    obs[:, layout["spacing"]] = inp.spacing[:, None]
    obs[:, layout["ring_gap"]] = inp.ring_gap
    obs[:, layout["ring_uid"]] = inp.ring_uid
    rel_preview = to_robot_frame(inp.preview - inp.position[:, None, :], h)
    obs[:, layout["preview"]] = rel_preview.reshape(n, -1)

    k = layout.n_neighbours
    rows = inp.neighbour_rows
    present = rows >= 0
    safe = np.where(present, rows, 0)
    nb = np.zeros((n, k, 8))
    nb[..., 0] = present
    nb[..., 1:3] = to_robot_frame(inp.position[safe] - inp.position[:, None, :], h)
    nb[..., 3:5] = to_robot_frame(inp.velocity[safe] - inp.velocity[:, None, :], h)
    nb[..., 5] = inp.uid[safe]
    nb[..., 6] = inp.assigned[safe]
    nb[..., 7] = inp.assigned[safe] >= 0
    nb[~present] = 0.0
    nb[~present, 5:7] = -1.0
    obs[:, layout["neighbours"]] = nb.reshape(n, -1)

    c_used = inp.curve_distance.shape[1]
    cv = np.zeros((n, layout.n_curves, 5))
    rel = inp.curve_point - inp.position[:, None, :]
    norm = np.maximum(np.hypot(rel[..., 0], rel[..., 1]), 1e-12)[..., None]
    cv[:, :c_used, 0] = 1.0
    cv[:, :c_used, 1] = inp.curve_distance
    cv[:, :c_used, 2:4] = to_robot_frame(rel / norm, h)
    cv[:, :c_used, 4] = inp.refused
    obs[:, layout["curves"]] = cv.reshape(n, -1)

    obs[:, layout["status"]] = np.stack(
        (inp.assigned >= 0, inp.uid, inp.target, inp.assigned), axis=1
    )
    obs[:, layout["inbox"]] = inp.inbox.reshape(n, -1)
    np.clip(obs, layout.low, layout.high, out=obs)
    return obs.astype(np.float32)
