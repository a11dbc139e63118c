"""Compiled fast path of `ReferencePolicy`: the same decisions and actions, fewer Python steps.

Two numba kernels over the batch of observations (n, D):

`classify`
    decides, from the observation and an array mirror of each robot's protocol memory
    (`ProtocolTable`), the protocol step of every robot with an empty inbox whose step is one
    of the common ones: nothing to do, send the outbox's next message, send a request or a
    claim, drop expired ring memory. It returns the target curve, mode and message
    `RobotProtocol.step` would return and the memory change (`effect`) for the caller to apply;
    every other robot (messages to read, timeouts, retries, reservations to drop) goes through
    `RobotProtocol.step` as before. The test is conservative: in doubt, the slow way.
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


# columns of ProtocolTable.ints
(KNOWN, OUT_N, TARGET, REFUSED, WAITING, RETRY, N_RES, H_TYPE, H_TO, H_K, H_J, H_B0,
 H_B1) = range(13)
# columns of ProtocolTable.times [s]
WAITING_SINCE, RETRY_AT, LAST_CLAIM, LAST_REPLY, MEMORY_OLDEST, OFF_CURVE_OLDEST = range(6)
# effects returned by `classify`, applied to the robot's RobotProtocol by the caller
POP, REQUEST, CLAIM, EXPIRE_MEMORY = 1, 2, 4, 8


class ProtocolTable:
    """Array mirror, indexed by uid, of the memory of each robot's `RobotProtocol` that
    `classify` reads. Refreshed from the object whenever its memory changes (its step, or an
    effect of `classify`); a robot that `classify` decides changes no memory but for the
    effects, so the mirror stays exact.

    ints (U, 13): known, outbox length, target curve (the first that has not refused it), any
    refused, waiting for a reply, retry pending, number of reservations, the outbox's first
    message (type, to, uid_k, uid_j, b0, b1). times (U, 6) [s]: waiting since, retry at, last
    claim, last reply, oldest originated / passed entry, oldest off_curve entry (inf if none).
    res (U, MAX_RESERVATIONS, 4): uid_k, gap0 [m], ahead (0/1), until [s].
    """

    def __init__(self, size: int) -> None:
        self.ints = np.zeros((size, 13), dtype=np.int64)
        self.times = np.zeros((size, 6))
        self.res = np.zeros((size, MAX_RESERVATIONS, 4))

    @property
    def size(self) -> int:
        return int(self.ints.shape[0])

    def grow(self, size: int) -> None:
        """Room for uids below `size` (new rows unknown)."""
        old = self.size
        if size > old:
            size = max(size, 2 * old)
            self.ints = np.concatenate((self.ints, np.zeros((size - old, 13), dtype=np.int64)))
            self.times = np.concatenate((self.times, np.zeros((size - old, 6))))
            self.res = np.concatenate((self.res, np.zeros((size - old, MAX_RESERVATIONS, 4))))

    def forget(self, uid: int) -> None:
        self.ints[uid, KNOWN] = 0

    def refresh(self, uid: int, proto) -> None:
        """Copy the memory of `proto` (a `RobotProtocol`) into row `uid`."""
        res = proto.reservations
        out = proto.outbox
        head = out[0] if out else None
        ws, ra = proto.waiting_since, proto.retry_at
        self.ints[uid] = (
            1, len(out), proto.target_curve(), bool(proto.refused), ws is not None,
            ra is not None, len(res),
            int(head.type) if head else 0, head.to if head else -1, head.uid_k if head else -1,
            head.uid_j if head else -1, bool(head.b0) if head else 0, bool(head.b1) if head else 0)
        memory = min(min(proto.originated.values(), default=np.inf),
                     min(proto.passed.values(), default=np.inf))
        self.times[uid] = (ws if ws is not None else 0.0, ra if ra is not None else 0.0,
                           proto.last_claim, proto.last_reply, memory,
                           min(proto.off_curve.values(), default=np.inf))
        for i, r in enumerate(res[:MAX_RESERVATIONS]):
            self.res[uid, i] = (r.uid_k, r.gap0, r.ahead, r.until)


def offsets(layout) -> NDArray[np.int64]:
    """Start indices of the observation fields the kernels read, in `_FIELDS` order."""
    return np.array([layout[f].start for f in _FIELDS], dtype=np.int64)


_FIELDS = ("velocity", "curve_distance", "curve_point", "curve_tangent", "curve_curvature",
           "desired_speed", "spacing", "ring_gap", "ring_uid", "preview", "neighbours", "curves",
           "status", "inbox")
(_VEL, _DIST, _CP, _TAN, _KAPPA, _DESIRED, _SPACING, _GAP, _RING, _PREVIEW, _NB, _CURVES,
 _STATUS, _INBOX) = range(len(_FIELDS))


@numba.njit(cache=True)
def classify(obs, uids, now, off, n_nb, n_curves, n_inbox, t_ints, t_times, t_res,
             reply_timeout, claim_retry, request_range, clear_distance, claim_tolerance):
    """Mode (n,) (TRACK .. STOP, or SLOW), target curve (n,), message (n, 6) (type, to, uid_k,
    uid_j, b0, b1) and effects (n,) (POP | REQUEST | CLAIM | EXPIRE_MEMORY) of each robot with an
    empty inbox whose protocol step `classify` can decide; see `RobotProtocol.step` for the
    rules mirrored here. SLOW rows must go through `RobotProtocol.step`."""
    n = obs.shape[0]
    mode = np.full(n, SLOW, dtype=np.int64)
    target = np.full(n, -1, dtype=np.int64)
    msg = np.zeros((n, 6), dtype=np.int64)
    msg[:, 1:4] = -1
    effect = np.zeros(n, dtype=np.int64)
    for r in range(n):
        o = obs[r]
        u = uids[r]
        t = t_ints[u]
        if t[KNOWN] == 0 or t[N_RES] > MAX_RESERVATIONS:
            continue
        quiet = True
        for b in range(n_inbox):
            if not (np.float64(o[off[_INBOX] + 7 * b]) < 0.5):
                quiet = False
                break
        if not quiet:
            continue
        # _expire
        expire = 0 if now - t_times[u, MEMORY_OLDEST] < reply_timeout else EXPIRE_MEMORY
        admitted = np.float64(o[off[_STATUS]]) > 0.5
        spacing = np.float64(o[off[_SPACING]])
        gap_a = np.float64(o[off[_GAP]])
        gap_b = np.float64(o[off[_GAP] + 1])
        ring_a = np.int64(np.rint(np.float64(o[off[_RING]])))
        ring_b = np.int64(np.rint(np.float64(o[off[_RING] + 1])))
        if t[N_RES] > 0:
            if not admitted:
                continue
            keep = True
            for i in range(t[N_RES]):
                gap = gap_a if t_res[u, i, 2] != 0.0 else min(gap_a, gap_b)
                shrunk = gap < t_res[u, i, 1] - 0.5 * spacing
                k = np.int64(t_res[u, i, 0])
                if not (now < t_res[u, i, 3]) or k == ring_a or k == ring_b or shrunk:
                    keep = False
                    break
            if not keep:
                continue
        waiting = t[WAITING] != 0
        if waiting and now - t_times[u, WAITING_SINCE] > reply_timeout:
            continue
        pop = t[OUT_N] > 0  # the message this step is the outbox's first, else none
        if pop:
            for c in range(6):
                msg[r, c] = t[H_TYPE + c]
        if admitted:
            if t[REFUSED] != 0 or waiting or t[RETRY] != 0:
                continue
            mode[r] = TRACK
            target[r] = np.int64(np.rint(np.float64(o[off[_STATUS] + 3])))
            effect[r] = expire | (POP if pop else 0)
            continue
        # _seek
        if t[RETRY] != 0 and now >= t_times[u, RETRY_AT]:
            continue
        c = t[TARGET]
        if c < 0:
            if t[RETRY] == 0:
                continue
            clear = True
            for ci in range(n_curves):
                if not (abs(np.float64(o[off[_CURVES] + 5 * ci + 1])) >= clear_distance):
                    clear = False
            mode[r] = STOP if clear else CLEAR
            effect[r] = expire | (POP if pop else 0)
            continue
        if np.int64(np.rint(np.float64(o[off[_STATUS] + 2]))) != c:
            mode[r] = HOLD
            target[r] = c
            effect[r] = expire | (POP if pop else 0)
            continue
        off_curve = t_times[u, OFF_CURVE_OLDEST] < np.inf
        if off_curve and not (now - t_times[u, OFF_CURVE_OLDEST] < reply_timeout):
            continue  # off_curve entries expire
        j = -1  # the nearest admitted robot of c within request_range, first of equals
        dj = np.inf
        seen = False  # an admitted robot of c at any distance
        for s in range(n_nb):
            q = off[_NB] + 8 * s
            if (np.float64(o[q]) > 0.5 and np.float64(o[q + 7]) > 0.5
                    and np.rint(np.float64(o[q + 6])) == c):
                d = math.hypot(np.float64(o[q + 1]), np.float64(o[q + 2]))
                if d <= request_range and (j < 0 or d < dj):
                    j = np.int64(np.rint(np.float64(o[q + 5])))
                    dj = d
                if d <= np.inf:
                    seen = True
        target[r] = c
        effect[r] = expire | (POP if pop else 0)
        if waiting:
            mode[r] = HOLD
            continue
        if j >= 0 and not pop and now - t_times[u, LAST_REPLY] >= claim_retry:
            if off_curve:  # j must skip robots that replied "not on the curve"
                mode[r] = SLOW
                continue
            mode[r] = HOLD
            msg[r, 0] = 1  # MsgType.REQUEST
            msg[r, 1] = j
            msg[r, 2] = u
            effect[r] |= REQUEST
            continue
        if seen:
            mode[r] = HOLD
            continue
        if (abs(np.float64(o[off[_DIST]])) < 0.8 * claim_tolerance and not pop
                and now - t_times[u, LAST_CLAIM] >= claim_retry):
            mode[r] = APPROACH
            msg[r, 0] = 4  # MsgType.CLAIM
            effect[r] |= CLAIM
            continue
        mode[r] = APPROACH
    return mode, target, msg, effect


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
