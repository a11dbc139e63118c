"""The phases after the message bus as one compiled call: the pipeline's path for one curve
with the built-in observation builder and reward terms; on a step in which the bus is idle,
the projection onto the curve too (nothing the bus does then depends on it).

Preview points and curvature, rings, sensing neighbours, observation rows, reward rows and the
built-in reward terms of every row, through the same compiled kernels the general path calls
one at a time (`curve_env.curves.base.curvature_points`, `neighbours._grouped_ring`,
`neighbours._grouped_nearest`, `observations._build`, `rewards.reward_rows`,
`rewards._builtin`), in one dispatch: each kernel call from Python unboxes its 8-27 arrays
and the Python around it builds inputs and outputs, several microseconds a phase at 10 robots.

`Scratch` holds the arrays only the call reads back (curvature, preview points, ring rows,
neighbour rows, ...), and the per-row results a step hands on only to be copied (projection,
rewards, terms, rings: the env copies them into its `StepRecord`, the batched env into its
per-slot arrays), made once per row count; the observations, handed out as they are, are new
each step.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from curve_env.curves.base import _track, curvature_points
from curve_env.neighbours import _grouped_nearest, _grouped_ring
from curve_env.observations import _build
from curve_env.rewards import _builtin, reward_rows


class Scratch:
    """The fused call's inner arrays for n rows (P preview points, K neighbours, C curves)."""

    def __init__(self, n: int, n_preview: int, n_neighbours: int, n_curves: int,
                 spacing: float, n_terms: int) -> None:
        self.n = n
        self.info_floats = np.empty((n_terms + 3, n))
        """(T + 3, n) the rows' reward terms, u [m], distance [m] and along speed [m/s]: the
        float info columns in the infos' order, as one array (one `tolist` for all of them)"""
        terms, u, distance, along = (self.info_floats[:n_terms], *self.info_floats[n_terms:])
        point = np.empty((n, 2))
        self.projection = (u, distance, point, np.empty((n, 2)), u[:, None], distance[:, None],
                           point[:, None])
        """the rows' u [m], distance [m], point [m], tangent (n,) (n,) (n, 2) (n, 2), and
        u, distance and point as (n, 1) and (n, 1, 2) views (the C = 1 forms)"""
        self.results = (along, np.empty((n, 2)), np.empty(n, dtype=np.bool_), np.empty(n), terms)
        """the rows' along speed [m/s], ring gaps [m], has_ring, reward and reward terms (T, n)"""
        self.spacing = np.full(n, spacing)
        """(n,) the one curve's spacing u_d [m] in every row"""
        self.field_f = np.zeros(n)  # stays zero for a curve that is not implicit
        self.field_grad = np.zeros((n, 2))
        self.desired: NDArray[np.float64] | None = None
        """(n,) the desired speed [m/s] where it is the same every step (the caller's)"""
        self.arrays = (
            np.empty(n, dtype=np.bool_),  # admitted
            np.empty(n),  # curvature [1/m]
            np.empty((n, n_preview, 2)),  # preview points [m]
            np.empty((n, 2), dtype=np.int64),  # ring uids
            np.empty((n, n_neighbours), dtype=np.int64),  # neighbour rows
            np.empty((n, n_curves), dtype=np.bool_),  # refused
            np.empty(n, dtype=np.bool_),  # on_assigned
            np.empty(n),  # contacts
            np.empty(n),  # sent
        )
        """`after_bus`'s scratch arguments, in its order"""


@numba.njit(cache=True)
def after_bus(track, hint, uid, position, heading, velocity, angular_velocity, target, assigned,
              u, distance, point, tangent, curve_distance, curve_point, desired_speed, spacing,
              refused_all, rows, inbox, field_f, field_grad, robot_contacts, wall_contacts,
              sent_count, starts, lengths, ds, arc, seglen, vcurv, vx, vy, sx, sy, length,
              inv_len2, direc, vtan, orientation, rank, boxes, h_max, n_neighbours, radius,
              n_curves, low, high, weights, max_speed, admitted, curvature, preview, ring_uid,
              neighbour_rows, refused, on_assigned, contacts, sent, obs, along, ring_gap,
              has_ring, total, terms):  # pragma: no cover
    """The general path's kernels in its order, into the arrays given: with `track`, first
    the projection onto the curve (`Curve.track`'s `_track` from the rows' `hint` (n,) [m]
    into `u`, `point`, `distance`, `tangent`, of which `curve_distance` and `curve_point`
    are (n, 1) views), returning False with nothing else done if a position or hint is not
    finite; then `admitted` (assigned >= 0), curvature and `preview` points (`ds` (P,) [m]
    ahead on the curve of `arc` ... `length`), rings (`ring_uid`, `ring_gap`), sensing
    neighbours (`neighbour_rows`, `n_neighbours` within `radius` [m]), each row's refusals
    (`refused` = `refused_all[rows]`), observation rows `obs` (n, D), then the reward rows
    (`along`, `has_ring`, `on_assigned`, `contacts`, `sent`) and the built-in terms (`total`,
    `terms`). Returns True."""
    if track and not _track(position, hint, u, point, distance, tangent, arc, seglen, vcurv, vx,
                            vy, sx, sy, length, inv_len2, direc, vtan, orientation, rank, boxes,
                            h_max):
        return False
    for r in range(rows.shape[0]):
        admitted[r] = assigned[r] >= 0
        for c in range(refused.shape[1]):
            refused[r, c] = refused_all[rows[r], c]
    curvature_points(u, ds, arc, seglen, vcurv, vx, vy, sx, sy, length, curvature, preview)
    _grouped_ring(target, u, admitted, lengths, uid, starts, ring_uid, ring_gap)
    _grouped_nearest(position, starts, n_neighbours, radius, neighbour_rows)
    _build(uid, position, heading, velocity, angular_velocity, target, assigned, distance,
           point, tangent, curvature, desired_speed, spacing, ring_gap, ring_uid, preview,
           neighbour_rows, curve_distance, curve_point, refused, inbox, field_f, field_grad,
           n_curves, low, high, obs)
    reward_rows(velocity, tangent, ring_uid, admitted, target, assigned, robot_contacts,
                wall_contacts, sent_count, along, has_ring, on_assigned, contacts, sent)
    _builtin(weights, on_assigned, distance, spacing, ring_gap, has_ring, along, desired_speed,
             max_speed, contacts, sent, total, terms)
    return True
