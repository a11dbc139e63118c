"""Observations: a pure function from per-robot arrays to the (n, D) float32 observation."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from curve_env.spaces import ObsLayout


@dataclass
class ObsInputs:
    """Everything one step's observations are made of; rows are the alive robots.

    Not frozen: a frozen dataclass sets each of its 23 fields through `object.__setattr__`,
    about 3 us of every env step; the pipeline makes one per step and nothing writes to it."""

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
    implicit_f: NDArray  # (n,) the target curve's own f at the robot (0 if not implicit)
    implicit_grad: NDArray  # (n, 2) grad f there, world frame (0 if not implicit)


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
    if n == 0:
        return np.zeros((0, layout.size), dtype=np.float32)
    if (inp.preview.shape[1], inp.neighbour_rows.shape[1], inp.inbox.shape[1]) != (
            layout.n_preview, layout.n_neighbours, layout.n_inbox):
        raise ValueError("preview, neighbour_rows and inbox must match the layout")
    if layout.size != 22 + 2 * layout.n_preview + 8 * layout.n_neighbours + 5 * layout.n_curves \
            + 7 * layout.n_inbox:
        raise ValueError("observation layout does not match the compiled builder")
    f64, i64 = np.float64, np.int64
    out = np.empty((n, layout.low.shape[0]), dtype=np.float32)
    _build(
        np.asarray(inp.uid, dtype=i64), np.asarray(inp.position, dtype=f64),
        np.asarray(inp.heading, dtype=f64), np.asarray(inp.velocity, dtype=f64),
        np.asarray(inp.angular_velocity, dtype=f64), np.asarray(inp.target, dtype=i64),
        np.asarray(inp.assigned, dtype=i64), np.asarray(inp.distance, dtype=f64),
        np.asarray(inp.point, dtype=f64), np.asarray(inp.tangent, dtype=f64),
        np.asarray(inp.curvature, dtype=f64), np.asarray(inp.desired_speed, dtype=f64),
        np.asarray(inp.spacing, dtype=f64), np.asarray(inp.ring_gap, dtype=f64),
        np.asarray(inp.ring_uid, dtype=i64), np.asarray(inp.preview, dtype=f64),
        np.asarray(inp.neighbour_rows, dtype=i64), np.asarray(inp.curve_distance, dtype=f64),
        np.asarray(inp.curve_point, dtype=f64), np.asarray(inp.refused, dtype=np.bool_),
        np.asarray(inp.inbox, dtype=np.float32), np.asarray(inp.implicit_f, dtype=f64),
        np.asarray(inp.implicit_grad, dtype=f64), layout.n_curves,
        layout.low.astype(f64), layout.high.astype(f64), out,
    )
    return out


def build_rows(inp: ObsInputs, layout: ObsLayout, low: NDArray[np.float64],
               high: NDArray[np.float64]) -> NDArray[np.float32]:
    """`build` for inputs the env made itself (arrays already of the right dtypes and shapes,
    at least one row) with the layout's bounds as float64 `low`, `high`: no conversions."""
    out = np.empty((inp.uid.shape[0], low.shape[0]), dtype=np.float32)  # no kernel's own: boxing
    _build(inp.uid, inp.position, inp.heading, inp.velocity, inp.angular_velocity,
           inp.target, inp.assigned, inp.distance, inp.point, inp.tangent, inp.curvature,
           inp.desired_speed, inp.spacing, inp.ring_gap, inp.ring_uid, inp.preview,
           inp.neighbour_rows, inp.curve_distance, inp.curve_point, inp.refused,
           inp.inbox, inp.implicit_f, inp.implicit_grad, layout.n_curves, low, high, out)
    return out


@numba.njit(cache=True)
def _build(uid, position, heading, velocity, angular_velocity, target, assigned, distance, point,
           tangent, curvature, desired_speed, spacing, ring_gap, ring_uid, preview,
           neighbour_rows, curve_distance, curve_point, refused, inbox, implicit_f,
           implicit_grad, n_curves, low, high, out):  # pragma: no cover
    """Rows of the observation in layout order (see `ObsLayout`), clipped, as float32 into
    `out` (n, D).

    Robot-frame rotations are those of `to_robot_frame`, operation for operation."""
    n, n_preview, k = uid.shape[0], preview.shape[1], neighbour_rows.shape[1]
    c_used, n_inbox = curve_distance.shape[1], inbox.shape[1]
    d = low.shape[0]
    row = np.zeros(d)
    for r in range(n):
        c, s = math.cos(heading[r]), math.sin(heading[r])
        px, py = position[r, 0], position[r, 1]
        vx, vy = velocity[r, 0], velocity[r, 1]
        row[0], row[1] = c * vx + s * vy, -s * vx + c * vy
        row[2] = angular_velocity[r]
        row[3] = distance[r]
        x, y = point[r, 0] - px, point[r, 1] - py
        row[4], row[5] = c * x + s * y, -s * x + c * y
        x, y = tangent[r, 0], tangent[r, 1]
        row[6], row[7] = c * x + s * y, -s * x + c * y
        row[8] = curvature[r]
        row[9] = desired_speed[r]
        row[10] = spacing[r]
        row[11], row[12] = ring_gap[r, 0], ring_gap[r, 1]
        row[13], row[14] = ring_uid[r, 0], ring_uid[r, 1]
        j = 15
        for q in range(n_preview):
            x, y = preview[r, q, 0] - px, preview[r, q, 1] - py
            row[j], row[j + 1] = c * x + s * y, -s * x + c * y
            j += 2
        for q in range(k):
            o = neighbour_rows[r, q]
            if o >= 0:
                row[j] = 1.0
                x, y = position[o, 0] - px, position[o, 1] - py
                row[j + 1], row[j + 2] = c * x + s * y, -s * x + c * y
                x, y = velocity[o, 0] - vx, velocity[o, 1] - vy
                row[j + 3], row[j + 4] = c * x + s * y, -s * x + c * y
                row[j + 5] = uid[o]
                row[j + 6] = assigned[o]
                row[j + 7] = 1.0 if assigned[o] >= 0 else 0.0
            else:
                for f in range(8):
                    row[j + f] = 0.0
                row[j + 5] = row[j + 6] = -1.0
            j += 8
        for q in range(n_curves):
            if q < c_used:
                x, y = curve_point[r, q, 0] - px, curve_point[r, q, 1] - py
                norm = max(math.hypot(x, y), 1e-12)
                x, y = x / norm, y / norm
                row[j] = 1.0
                row[j + 1] = curve_distance[r, q]
                row[j + 2], row[j + 3] = c * x + s * y, -s * x + c * y
                row[j + 4] = 1.0 if refused[r, q] else 0.0
            else:
                for f in range(5):
                    row[j + f] = 0.0
            j += 5
        row[j] = 1.0 if assigned[r] >= 0 else 0.0
        row[j + 1], row[j + 2], row[j + 3] = uid[r], target[r], assigned[r]
        j += 4
        for q in range(n_inbox):
            for f in range(7):
                row[j] = inbox[r, q, f]
                j += 1
        row[j] = implicit_f[r]
        x, y = implicit_grad[r, 0], implicit_grad[r, 1]
        row[j + 1], row[j + 2] = c * x + s * y, -s * x + c * y
        for j in range(d):
            out[r, j] = min(max(row[j], low[j]), high[j])
