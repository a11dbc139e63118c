"""The paper's control laws as pure functions over batches of robots (rows), in the robot frame.

All vectors are in each robot's own frame (x along the heading, y to the left), as the
observation gives them; for holonomic robots the heading stays 0, so this frame is the world
frame. Shapes: n robots, P preview points, K neighbour slots.

Control law (paper, eq. 2 with eqs. 7-10 and, for parametric curves, eqs. 22-26)
-------------------------------------------------------------------------------
    F = attraction + f_r + f_q

* parametric attraction (eqs. 23-26): K (g((u* + ds) mod L) - x). The point g(u* + ds) is read
  from the observation: the closest point (u*) and the preview points (u* + preview_distances)
  form a polyline, interpolated at arc length ds (`carrot`).
* implicit attraction (eqs. 2-6): -K grad f^2 + f_t with f > 0 outside and f_t = omega R_theta
  (-grad f^2 / |grad f^2|), theta = -pi/2 outside, +pi/2 inside. Since -grad f^2 / |grad f^2| =
  -sign(f) grad f / |grad f|, both sides give f_t = omega R_{+pi/2} grad f / |grad f|, and so
  does eq. 6 on the curve (x_p on the normal through x_i): one formula everywhere. omega > 0
  travels counter-clockwise (Fig. 1); a clockwise curve gets -omega. f is either the curve's own
  field (the observation's `implicit_f`, `implicit_grad`) or the signed distance d, whose
  gradient is the outward normal: then -K grad d^2 = 2 K (closest point - x).
* f_r (eqs. 8-9): sum over neighbours j closer than d_s of K_r (d_s - d_ij) (x_i - x_j) / d_ij.
* f_q (eq. 10): along the tangent, K_u (u_d - gap_behind)+ forward and K_u (u_d - gap_ahead)+
  backward, from the ring gaps to the admitted neighbours on the curve.
* gap closing (beyond the paper; `Preset.chase_speed` > 0, on in the e-puck preset): b times an
  along-curve velocity that merges a ring's chains, so that a ring of fewer than N robots keeps
  at most one gap out of the radio's reach, the ring a protocol can count (`gap_closing`). Only
  robots that learned, within CHASE_WINDOW, that their ring has two gaps out of reach use it
  (a leg of the safe protocol ended at a second gap: `RobotProtocol.chase_at`); every other
  robot runs the paper's law.

Dynamics: the paper's point mass uses x'' = F - b x' (`acceleration`). A velocity-commanded
robot (the e-puck's wheels are speed-servoed) uses the overdamped limit of the same law,
b x' = F, i.e. the commanded velocity is F / b (`velocity`): its equilibria and steady speed are
those of the paper's law (eq. 20: x'_par -> omega / b; here K ds / b), without the transient.

Unicycle conversion (feedback linearization of a point P at look-ahead l ahead of the axle):
P = x + l (cos phi, sin phi) has velocity, in the robot frame, (v, l * omega). To give P the
desired velocity V = (V_x, V_y): v = V_x, omega = V_y / l. With `turn_feedforward`, V_y gets
l * kappa * (V . t) added, the turn rate of a robot following the curve, so that the axle (whose
position the observation and the metrics use), not P, runs on the curve. The command is then
scaled so no wheel exceeds its limit (keeping v : omega) and normalised by v_max, omega_max.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from curve_env.robot import RobotParams, wheel_limit


def lookahead_arc(omega: float, unit: str, K: float, b: float, desired: NDArray,
                  nominal_speed: float, point_spacing: NDArray) -> NDArray:
    """Arc length ds (n,) [m] from the curve point u* to the attraction point g(u* + ds).

    unit 'points': omega points of local spacing point_spacing (n,) [m] times desired / nominal
    (the observed desired speed carries the speed profile, i.e. the local point density);
    'm': omega metres; 'speed': chosen so the steady speed K ds / b is omega * desired [m/s].
    """
    desired = np.asarray(desired, dtype=np.float64)
    if unit == "points":
        return omega * np.asarray(point_spacing, dtype=np.float64) * desired / nominal_speed
    if unit == "m":
        return np.full_like(desired, omega)
    if unit == "speed":
        return omega * desired * b / K
    raise ValueError(f"unit must be 'points', 'm' or 'speed', got {unit!r}")


def carrot(curve_point: NDArray, preview: NDArray, preview_arc: NDArray, ds: NDArray) -> NDArray:
    """Point g(u* + ds) relative to the robot (n, 2) [m], by linear interpolation along the polyline
    (closest point (n, 2), preview points (n, P, 2)) whose arc lengths from u* are
    (0, preview_arc (P,)). ds (n,) beyond the last preview point extrapolates along the last chord.
    """
    pts = np.concatenate((curve_point[:, None, :], preview), axis=1)  # (n, P+1, 2)
    arcs = np.concatenate(([0.0], np.asarray(preview_arc, dtype=np.float64)))  # (P+1,)
    ds = np.clip(np.asarray(ds, dtype=np.float64), 0.0, None)
    i = np.clip(np.searchsorted(arcs, ds, side="right") - 1, 0, arcs.size - 2)  # (n,)
    frac = (ds - arcs[i]) / (arcs[i + 1] - arcs[i])
    rows = np.arange(pts.shape[0])
    return pts[rows, i] + frac[:, None] * (pts[rows, i + 1] - pts[rows, i])


def parametric_attraction(K: float, curve_point: NDArray, preview: NDArray,
                          preview_arc: NDArray, ds: NDArray) -> NDArray:
    """-grad U_att^omega = K (g(u* + ds) - x) (eqs. 25-26) -> (n, 2)."""
    return K * carrot(curve_point, preview, preview_arc, ds)


def implicit_attraction(K: float, omega_t: NDArray, f: NDArray, grad: NDArray,
                        travel: NDArray) -> NDArray:
    """-K grad f^2 + f_t (eqs. 2-6) from f (n,) and grad f (n, 2) at the robots -> (n, 2).

    f > 0 outside; omega_t (n,) is |f_t| (the steady along-curve speed is omega_t / b); travel
    (n,) is +1 for counter-clockwise curves, -1 for clockwise ones. Where grad f = 0 (a critical
    point of f, off the curve) eq. 3 is undefined and f_t is 0.
    """
    f = np.asarray(f, dtype=np.float64)
    grad_term = -2.0 * K * f[:, None] * grad  # -K grad f^2 = -2 K f grad f
    norm = np.hypot(grad[:, 0], grad[:, 1])
    scale = np.asarray(omega_t, dtype=np.float64) * travel / np.where(norm > 0.0, norm, np.inf)
    return grad_term + scale[:, None] * np.stack((-grad[:, 1], grad[:, 0]), axis=1)


def repulsion(K_r: float, d_s: float | NDArray, neighbours: NDArray) -> NDArray:
    """f_r (eqs. 8-9) from the neighbour slots (n, K, 8) (present, rel x, rel y, ...) -> (n, 2).

    `d_s` [m] is a number or an array broadcasting to (n, K) (a safety distance per pair)."""
    present = neighbours[..., 0] > 0.5
    rel = neighbours[..., 1:3]
    d = np.hypot(rel[..., 0], rel[..., 1])
    active = present & (d < d_s)
    mag = np.where(active, K_r * (d_s - d) / np.maximum(d, 1e-9), 0.0)  # (n, K)
    return -(mag[..., None] * rel).sum(axis=1)


def spacing_force(K_u: float, u_d: NDArray, ring_gap: NDArray, tangent: NDArray,
                  active: NDArray) -> NDArray:
    """f_q (eq. 10) along the tangent (n, 2) from ring gaps (n, 2) (ahead, behind) [m]."""
    push = np.clip(u_d - ring_gap[:, 1], 0.0, None) - np.clip(u_d - ring_gap[:, 0], 0.0, None)
    return np.where(np.asarray(active)[:, None], K_u * push[:, None] * tangent, 0.0)


CHASE_MARGIN = 1.05
"""gap closing: a robot follows the robot ahead while its gap is above CHASE_MARGIN u_d"""
CHASE_GAIN = 4.0
"""gap closing: a follower's speed per metre of gap above CHASE_MARGIN u_d [1/s]"""
CHASE_FOLLOW = 1.5
"""gap closing: a follower's top speed, as a multiple of `Preset.chase_speed` (above every
chain head's, so a chain keeps up with its head)"""
CHASE_WINDOW = 40.0
"""gap closing: how long a robot closes gaps after it learned that its ring has two gaps out of
reach [s]"""


@numba.njit(cache=True)
def chase_level(comm_radius: float, gap_ahead: float) -> float:
    """A chain head's share of `Preset.chase_speed`: comm_radius / gap_ahead (gap [m] to its
    robot ahead, out of the radio's reach comm_radius [m]), at most 1. Of two heads, the one
    with the shorter gap out of reach runs faster, so that gap closes first (equal shares
    would leave both gaps as they are)."""
    if gap_ahead <= comm_radius:
        return 1.0
    return comm_radius / gap_ahead


def gap_closing(chase_speed: float, level: NDArray, u_d: NDArray, gap_ahead: NDArray,
                has_ahead: NDArray, in_reach: NDArray, active: NDArray) -> NDArray:
    """Extra along-curve speed (n,) [m/s] that merges a ring's chains (beyond the paper).

    A chain is a run of admitted robots each in radio reach of the next (`in_reach` (n,): the
    robot ahead is, as the safe protocol's rule says: arc gap or sensed distance <= the radio's
    range): a ring with two or more robots out of reach of their robot ahead cannot be counted
    by any safe rule (docs/admission.md). A chain's head (its robot ahead out of reach) chases
    the chain ahead at `chase_speed` * level (level (n,) in (0, 1], `chase_level`: the shorter
    its gap, the faster, so two heads differ in speed and the shorter gap closes); a
    robot in reach of its robot ahead at an arc gap [m] above CHASE_MARGIN u_d follows at
    min(CHASE_GAIN (gap - CHASE_MARGIN u_d), CHASE_FOLLOW chase_speed). Rows without a robot
    ahead (`has_ahead` False) or not `active` get 0 (the policy makes active only robots
    that learned within CHASE_WINDOW that their ring has two gaps out of reach). At N robots
    every gap is u_d and nothing changes: the paper's law."""
    slack = gap_ahead - CHASE_MARGIN * u_d
    follow = np.minimum(CHASE_GAIN * slack, CHASE_FOLLOW * chase_speed)
    speed = np.where(~np.asarray(in_reach), chase_speed * level,
                     np.where(slack > 0.0, follow, 0.0))
    return np.where(np.asarray(active) & np.asarray(has_ahead), speed, 0.0)


def standoff_attraction(K: float, distance: NDArray, curve_point: NDArray, tangent: NDArray,
                        standoff: float) -> NDArray:
    """Attraction K (x_s - x) to the point x_s at `standoff` [m] from the curve on the robot's
    side of it, along the normal (no motion along the curve) -> (n, 2)."""
    n_out = outward_normal(distance, curve_point, tangent)
    side = np.where(distance < 0.0, -1.0, 1.0)
    return K * (curve_point + (side * standoff)[:, None] * n_out)


def outward_normal(distance: NDArray, curve_point: NDArray, tangent: NDArray) -> NDArray:
    """Unit normal pointing out of the enclosed region at the closest point (n, 2)."""
    norm = np.hypot(curve_point[:, 0], curve_point[:, 1])
    from_curve = -curve_point * (np.sign(distance) / np.maximum(norm, 1e-12))[:, None]
    right = np.stack((tangent[:, 1], -tangent[:, 0]), axis=1)  # outward for a CCW curve
    return np.where((norm > 1e-6)[:, None] & (distance != 0.0)[:, None], from_curve, right)


def saturate(V: NDArray, limit: float) -> NDArray:
    """V (n, 2) with its norm clipped at `limit` (direction kept)."""
    norm = np.hypot(V[:, 0], V[:, 1])
    return V * (limit / np.maximum(norm, limit))[:, None]


def to_velocity(F: NDArray, b: float) -> NDArray:
    """Velocity form of the law: x' = F / b (n, 2) [m/s]."""
    return F / b


def to_acceleration(F: NDArray, b: float, velocity: NDArray) -> NDArray:
    """Acceleration form (paper eq. 2): x'' = F - b x' (n, 2) [m/s^2]."""
    return F - b * velocity


def unicycle_command(V: NDArray, lookahead: float, curvature: NDArray | None,
                     tangent: NDArray | None, robot: RobotParams) -> NDArray:
    """Normalised (v / v_max, omega / omega_max) (n, 2) giving P (at `lookahead` l [m] ahead of
    the axle) the velocity V (n, 2) [m/s] in the robot frame; with `curvature` (n,) [1/m] and
    `tangent` (n, 2), the turn rate kappa * (V . t) of the curve is fed forward."""
    vy = V[:, 1].copy()
    if curvature is not None and tangent is not None:
        vy += lookahead * curvature * np.einsum("ij,ij->i", V, tangent)
    v, w = wheel_limit(V[:, 0], vy / lookahead, robot)
    return np.stack((v / robot.max_speed, w / robot.max_omega), axis=1)


def holonomic_command(accel: NDArray, robot: RobotParams) -> NDArray:
    """Normalised (ax, ay) / a_max (n, 2), the norm clipped at 1 (direction kept)."""
    a = accel / robot.max_accel
    norm = np.hypot(a[:, 0], a[:, 1])
    return a / np.maximum(norm, 1.0)[:, None]
