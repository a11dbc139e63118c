"""Compiled fast path of `ReferencePolicy`: the same decisions and actions, fewer Python steps.

Two numba kernels over the batch of observations (n, D):

`classify`
    decides, from the observation and an array mirror of each robot's protocol memory
    (`ProtocolTable`), which robots have nothing to do this step: their
    `RobotProtocol.step` would change no memory and send no message (empty inbox and outbox,
    nothing expiring, no request or claim due). For those it gives the target curve and motion
    mode `RobotProtocol.step` would return; the rest go through `RobotProtocol.step` as before.
    The test is conservative: a robot that might act goes the slow way.
`motion_actions`
    `ReferencePolicy.motion` and `_encode` fused, row by row: the control law of
    `baselines.controller` (same operations in the same order, float64) and the action encoding
    of `curve_env.spaces.ActionCodec`, written out as (n, 9) float32.

`ReferencePolicy(env, fast=False)` keeps the original per-robot path; `tests/test_reference_fastpath.py`
checks that both give the same actions.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

MODES = ("track", "approach", "hold", "clear", "stop")
"""mode codes 0..4 of `classify` and `motion_actions` (the names of `baselines.admission`)"""
TRACK, APPROACH, HOLD, CLEAR, STOP = range(5)
SLOW = -1
"""`classify` mode of a robot that must go through `RobotProtocol.step`"""
MAX_RESERVATIONS = 4
"""reservations mirrored per robot; a robot holding more always takes the slow path"""


class ProtocolTable:
    """Array mirror, indexed by uid, of the memory of each robot's `RobotProtocol` that
    `classify` reads. Refreshed from the object after each of its steps; a robot on the fast
    path changes no memory, so the mirror stays exact."""

    def __init__(self, size: int) -> None:
        self.known = np.zeros(size, dtype=np.bool_)
        self.busy = np.zeros(size, dtype=np.bool_)  # outbox not empty or too many reservations
        self.target = np.full(size, -1, dtype=np.int64)  # first curve that has not refused it
        self.refused = np.zeros(size, dtype=np.bool_)  # any curve refused it
        self.waiting = np.zeros(size, dtype=np.bool_)
        self.waiting_since = np.zeros(size)  # [s]
        self.retry = np.zeros(size, dtype=np.bool_)
        self.retry_at = np.zeros(size)  # [s]
        self.last_claim = np.zeros(size)  # [s]
        self.last_reply = np.zeros(size)  # [s]
        self.memory_oldest = np.full(size, np.inf)  # oldest originated / passed entry [s]
        self.off_curve_oldest = np.full(size, np.inf)  # oldest off_curve entry [s]
        self.n_res = np.zeros(size, dtype=np.int64)
        self.res_uid = np.zeros((size, MAX_RESERVATIONS), dtype=np.int64)
        self.res_gap0 = np.zeros((size, MAX_RESERVATIONS))  # [m]
        self.res_ahead = np.zeros((size, MAX_RESERVATIONS), dtype=np.bool_)
        self.res_until = np.zeros((size, MAX_RESERVATIONS))  # [s]

    @property
    def size(self) -> int:
        return int(self.known.shape[0])

    def grow(self, size: int) -> None:
        """Room for uids below `size` (new entries unknown)."""
        old = self.size
        if size <= old:
            return
        fresh = ProtocolTable(max(size, 2 * old))
        for name, value in vars(self).items():
            getattr(fresh, name)[:old] = value
        self.__dict__.update(vars(fresh))

    def forget(self, uid: int) -> None:
        self.known[uid] = False

    def refresh(self, uid: int, proto) -> None:
        """Copy the memory of `proto` (a `RobotProtocol`) into row `uid`."""
        self.known[uid] = True
        res = proto.reservations
        self.busy[uid] = bool(proto.outbox) or len(res) > MAX_RESERVATIONS
        self.target[uid] = proto.target_curve()
        self.refused[uid] = bool(proto.refused)
        self.waiting[uid] = proto.waiting_since is not None
        self.waiting_since[uid] = proto.waiting_since if proto.waiting_since is not None else 0.0
        self.retry[uid] = proto.retry_at is not None
        self.retry_at[uid] = proto.retry_at if proto.retry_at is not None else 0.0
        self.last_claim[uid] = proto.last_claim
        self.last_reply[uid] = proto.last_reply
        self.memory_oldest[uid] = min(min(proto.originated.values(), default=np.inf),
                                      min(proto.passed.values(), default=np.inf))
        self.off_curve_oldest[uid] = min(proto.off_curve.values(), default=np.inf)
        self.n_res[uid] = len(res)
        for i, r in enumerate(res[:MAX_RESERVATIONS]):
            self.res_uid[uid, i] = r.uid_k
            self.res_gap0[uid, i] = r.gap0
            self.res_ahead[uid, i] = r.ahead
            self.res_until[uid, i] = r.until


def offsets(layout) -> NDArray[np.int64]:
    """Start indices of the observation fields the kernels read, in `_FIELDS` order."""
    return np.array([layout[f].start for f in _FIELDS], dtype=np.int64)


_FIELDS = ("velocity", "curve_distance", "curve_point", "curve_tangent", "curve_curvature",
           "desired_speed", "spacing", "ring_gap", "ring_uid", "preview", "neighbours", "curves",
           "status", "inbox")
(_VEL, _DIST, _CP, _TAN, _KAPPA, _DESIRED, _SPACING, _GAP, _RING, _PREVIEW, _NB, _CURVES,
 _STATUS, _INBOX) = range(len(_FIELDS))


@numba.njit(cache=True)
def classify(obs, uids, now, off, n_nb, n_curves, n_inbox, t_known, t_busy, t_target, t_refused,
             t_waiting, t_waiting_since, t_retry, t_retry_at, t_last_claim, t_last_reply,
             t_memory_oldest, t_off_curve_oldest, t_n_res, t_res_uid, t_res_gap0, t_res_ahead,
             t_res_until, reply_timeout, claim_retry, request_range, clear_distance,
             claim_tolerance):
    """Mode (n,) (TRACK .. STOP, or SLOW) and target curve (n,) of each robot whose protocol step
    has nothing to do; see `RobotProtocol.step` for the rules mirrored here."""
    n = obs.shape[0]
    mode = np.full(n, SLOW, dtype=np.int64)
    target = np.full(n, -1, dtype=np.int64)
    for r in range(n):
        o = obs[r]
        u = uids[r]
        if not t_known[u] or t_busy[u]:
            continue
        quiet = True
        for b in range(n_inbox):
            if not (np.float64(o[off[_INBOX] + 7 * b]) < 0.5):
                quiet = False
                break
        if not quiet:
            continue
        # _expire: every originated / passed entry stays
        if not (now - t_memory_oldest[u] < reply_timeout):
            continue
        admitted = np.float64(o[off[_STATUS]]) > 0.5
        spacing = np.float64(o[off[_SPACING]])
        gap_a = np.float64(o[off[_GAP]])
        gap_b = np.float64(o[off[_GAP] + 1])
        ring_a = np.int64(np.rint(np.float64(o[off[_RING]])))
        ring_b = np.int64(np.rint(np.float64(o[off[_RING] + 1])))
        if t_n_res[u] > 0:
            if not admitted:
                continue
            keep = True
            for i in range(t_n_res[u]):
                gap = gap_a if t_res_ahead[u, i] else min(gap_a, gap_b)
                shrunk = gap < t_res_gap0[u, i] - 0.5 * spacing
                k = t_res_uid[u, i]
                if not (now < t_res_until[u, i]) or k == ring_a or k == ring_b or shrunk:
                    keep = False
                    break
            if not keep:
                continue
        if t_waiting[u] and now - t_waiting_since[u] > reply_timeout:
            continue
        if admitted:
            if t_refused[u] or t_waiting[u] or t_retry[u]:
                continue
            mode[r] = TRACK
            target[r] = np.int64(np.rint(np.float64(o[off[_STATUS] + 3])))
            continue
        # _seek
        if t_retry[u] and now >= t_retry_at[u]:
            continue
        c = t_target[u]
        if c < 0:
            if not t_retry[u]:
                continue
            clear = True
            for ci in range(n_curves):
                if not (abs(np.float64(o[off[_CURVES] + 5 * ci + 1])) >= clear_distance):
                    clear = False
            mode[r] = STOP if clear else CLEAR
            continue
        target[r] = c
        if np.int64(np.rint(np.float64(o[off[_STATUS] + 2]))) != c:
            mode[r] = HOLD
            continue
        if not (now - t_off_curve_oldest[u] < reply_timeout):
            target[r] = -1
            continue
        if t_waiting[u]:
            mode[r] = HOLD
            continue
        near = False  # an admitted robot of c within request_range (ignoring off_curve)
        seen = False  # one at any distance
        for s in range(n_nb):
            q = off[_NB] + 8 * s
            if (np.float64(o[q]) > 0.5 and np.float64(o[q + 7]) > 0.5
                    and np.rint(np.float64(o[q + 6])) == c):
                d = math.hypot(np.float64(o[q + 1]), np.float64(o[q + 2]))
                if d <= request_range:
                    near = True
                if d <= np.inf:
                    seen = True
        if near and now - t_last_reply[u] >= claim_retry:
            target[r] = -1
            continue
        if seen:
            mode[r] = HOLD
            continue
        if (abs(np.float64(o[off[_DIST]])) < 0.8 * claim_tolerance
                and now - t_last_claim[u] >= claim_retry):
            target[r] = -1
            continue
        mode[r] = APPROACH
    return mode, target


@numba.njit(cache=True)
def motion_actions(obs, mode, target, msg, off, n_nb, n_preview, n_curves, n_curve_slots, n_uid,
                   point_spacing, preview_arc, law, dynamics, holonomic, feedforward, unit, K,
                   K_u, K_r, b, omega, d_s, yield_distance, standoff, clear_distance, lookahead,
                   nominal_speed, top_speed, dt, max_speed, max_omega, half_axle, max_accel):
    """(n, 9) float32 actions: `ReferencePolicy.motion` and `_encode` for each row.

    msg (n, 6) int64: message type, to, uid_k, uid_j, b0, b1. law 0 parametric / 1 implicit;
    dynamics 0 velocity / 1 acceleration; unit 0 points / 1 m / 2 speed."""
    n = obs.shape[0]
    out = np.empty((n, 9), dtype=np.float32)
    for r in range(n):
        o = obs[r]
        m = mode[r]
        vx, vy = np.float64(o[off[_VEL]]), np.float64(o[off[_VEL] + 1])
        dist = np.float64(o[off[_DIST]])
        cpx, cpy = np.float64(o[off[_CP]]), np.float64(o[off[_CP] + 1])
        tx, ty = np.float64(o[off[_TAN]]), np.float64(o[off[_TAN] + 1])
        kappa = np.float64(o[off[_KAPPA]])
        desired = np.float64(o[off[_DESIRED]])
        u_d = np.float64(o[off[_SPACING]])
        gap_a, gap_b = np.float64(o[off[_GAP]]), np.float64(o[off[_GAP] + 1])
        obs_target = np.int64(np.rint(np.float64(o[off[_STATUS] + 2])))
        admitted = np.float64(o[off[_STATUS]]) > 0.5
        # lookahead_arc
        if unit == 0:
            h = point_spacing[min(max(obs_target, 0), n_curves - 1)]
            ds = omega * h * desired / nominal_speed
        elif unit == 1:
            ds = omega
        else:
            ds = omega * desired * b / K
        # attraction
        if law == 0:  # carrot
            dsc = max(ds, 0.0)
            i = 0  # searchsorted(arcs, dsc, 'right') - 1 over arcs = (0, preview_arc), clipped
            if dsc >= 0.0:
                i = 0
                for p in range(n_preview):
                    if preview_arc[p] <= dsc:
                        i = p + 1
            i = min(max(i, 0), n_preview - 1)
            a0 = 0.0 if i == 0 else preview_arc[i - 1]
            a1 = preview_arc[i]
            if i == 0:
                p0x, p0y = cpx, cpy
            else:
                p0x = np.float64(o[off[_PREVIEW] + 2 * (i - 1)])
                p0y = np.float64(o[off[_PREVIEW] + 2 * (i - 1) + 1])
            p1x = np.float64(o[off[_PREVIEW] + 2 * i])
            p1y = np.float64(o[off[_PREVIEW] + 2 * i + 1])
            frac = (dsc - a0) / (a1 - a0)
            ax = K * (p0x + frac * (p1x - p0x))
            ay = K * (p0y + frac * (p1y - p0y))
        else:  # implicit_attraction
            omega_t = K * ds
            gx, gy = 2.0 * K * cpx, 2.0 * K * cpy
            norm = math.hypot(cpx, cpy)
            ux, uy = cpx / max(norm, 1e-12), cpy / max(norm, 1e-12)
            if dist > 0.0:
                rx, ry = uy, -ux
            else:
                rx, ry = -uy, ux
            sign = -1.0 if rx * tx + ry * ty < 0.0 else 1.0
            if abs(dist) > 1e-4:
                dx, dy = sign * rx, sign * ry
            else:
                dx, dy = tx, ty
            ax, ay = gx + omega_t * dx, gy + omega_t * dy
        # repulsion, robots not admitted keeping d_s + yield_distance from admitted ones
        frx, fry = 0.0, 0.0
        for s in range(n_nb):
            q = off[_NB] + 8 * s
            yields = (not admitted) and np.float64(o[q + 7]) > 0.5
            dsp = d_s + yield_distance * (1.0 if yields else 0.0)
            rx_, ry_ = np.float64(o[q + 1]), np.float64(o[q + 2])
            d = math.hypot(rx_, ry_)
            mag = 0.0
            if np.float64(o[q]) > 0.5 and d < dsp:
                mag = K_r * (dsp - d) / max(d, 1e-9)
            frx += mag * rx_
            fry += mag * ry_
        frx, fry = -frx, -fry
        # spacing_force
        fqx, fqy = 0.0, 0.0
        if admitted and m == TRACK:
            push = max(u_d - gap_b, 0.0) - max(u_d - gap_a, 0.0)
            fqx, fqy = K_u * push * tx, K_u * push * ty
        # goal
        gx_, gy_ = 0.0, 0.0
        if m == TRACK or m == APPROACH:
            gx_, gy_ = ax, ay
        elif m == HOLD:
            t = target[r]
            if t >= 0 and t != obs_target:
                q = off[_CURVES] + 5 * min(max(t, 0), n_curves - 1)
                w = abs(np.float64(o[q + 1])) - standoff
                gx_ = K * np.float64(o[q + 2]) * w
                gy_ = K * np.float64(o[q + 3]) * w
            else:  # standoff_attraction
                norm = math.hypot(cpx, cpy)
                sgn = (1.0 if dist > 0.0 else (-1.0 if dist < 0.0 else 0.0)) / max(norm, 1e-12)
                if norm > 1e-6 and dist != 0.0:
                    nx, ny = -cpx * sgn, -cpy * sgn
                else:
                    nx, ny = ty, -tx
                side = -1.0 if dist < 0.0 else 1.0
                gx_ = K * (cpx + side * standoff * nx)
                gy_ = K * (cpy + side * standoff * ny)
        elif m == CLEAR:
            sx, sy = 0.0, 0.0
            for ci in range(n_curves):
                q = off[_CURVES] + 5 * ci
                near = max(clear_distance + 0.05 - abs(np.float64(o[q + 1])), 0.0)
                sx += np.float64(o[q + 2]) * near
                sy += np.float64(o[q + 3]) * near
            gx_, gy_ = -K * sx, -K * sy
        # dynamics
        if dynamics == 0:
            Vx, Vy = gx_ / b, gy_ / b
            norm = math.hypot(Vx, Vy)
            scale = top_speed / max(norm, top_speed)
            Vx = Vx * scale + (fqx + frx) / b
            Vy = Vy * scale + (fqy + fry) / b
            accx, accy = (Vx - vx) / dt, (Vy - vy) / dt
        else:
            accx = gx_ + fqx + frx - b * vx
            accy = gy_ + fqy + fry - b * vy
            Vx, Vy = vx + accx * dt, vy + accy * dt
        if holonomic:
            ax_, ay_ = accx / max_accel, accy / max_accel
            norm = max(math.hypot(ax_, ay_), 1.0)
            c0, c1 = ax_ / norm, ay_ / norm
        else:
            wy = Vy
            if feedforward:
                kap = kappa if (m == TRACK or m == APPROACH) else 0.0
                wy = Vy + lookahead * kap * (Vx * tx + Vy * ty)
            v = Vx
            w = wy / lookahead
            fastest = abs(v) + abs(w) * half_axle
            scale = max_speed / fastest if fastest > max_speed else 1.0
            c0, c1 = v * scale / max_speed, w * scale / max_omega
        # encode (ActionCodec bins: the centre of bin b of n is -1 + (2b + 1) / n)
        out[r, 0] = min(max(c0, -1.0), 1.0)
        out[r, 1] = min(max(c1, -1.0), 1.0)
        out[r, 2] = -1.0 + (2.0 * (target[r] + 1.0) + 1.0) / (n_curve_slots + 1)
        out[r, 3] = -1.0 + (2.0 * np.float64(msg[r, 0]) + 1.0) / 5
        for c in range(3):
            out[r, 4 + c] = -1.0 + (2.0 * (msg[r, 1 + c] + 1.0) + 1.0) / n_uid
        out[r, 7] = 1.0 if msg[r, 4] else -1.0
        out[r, 8] = 1.0 if msg[r, 5] else -1.0
    return out
