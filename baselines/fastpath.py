"""Compiled path of `ReferencePolicy`: the same decisions and actions without per-robot Python.

Numba kernels over the batch of observations (n, D), one call per step (`policy_step`):

`protocol_step`
    `baselines.admission.RobotProtocol.step` (the safe protocol, or Algorithms 1 and 2, requests,
    claims, timeouts, reservations) for every robot, its memory held in the arrays of `ProtocolState` instead of
    one Python object per robot; the same rules in the same order. It decodes each inbox row
    and hands it to the rule it is for, one compiled function each, named after it:
    `algorithm_1_request`, `algorithm_2_ring` (protocols paper and short), `safe_request`,
    `safe_loop_ring`, `safe_leg_out`, `safe_leg_back` (protocol safe), `on_reply`; then
    `expire`, and for a robot not admitted `seek`. A rule takes the memory arrays it changes
    and the robot's observation as scalars: every array argument of a call costs reference
    counts, so the per-robot calls (`seek`, `expire`) take no more arrays than they need.
`motion_actions`
    `ReferencePolicy.motion` and `_encode` fused, row by row: the control laws of
    `baselines.controller` (the same float64 operations in the same order) and the action
    encoding of `curve_env.spaces.ActionCodec`, written out as (n, 9) float32.

`ReferencePolicy(env, fast=False)` keeps the per-robot path (`RobotProtocol` objects and the
numpy laws), the reference these kernels mirror: `tests/test_reference_fastpath.py` checks that
both give the same actions. A rule changed in `admission.py` or `controller.py` must be changed
here too.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from baselines.admission import (
    BACKOFF_FACTORS,
    BUSY_GIVE_UP,
    CHAIN_MEMORY,
    ENTRY_OFFSET,
    HASH_MASK,
    HASH_MULTIPLIER,
    HASH_SHIFT,
    HASH_UID_STRIDE,
)
from baselines.controller import CHASE_FOLLOW, CHASE_GAIN, CHASE_MARGIN, CHASE_WINDOW, chase_level

TRACK, APPROACH, HOLD, CLEAR, STOP, SLIDE = range(6)
"""motion mode codes (`baselines.admission.TRACK` ...)"""


# columns of ProtocolState.ints
(KNOWN, WAITING, WAITING_FOR, WAITING_CURVE, RETRY, OUT_N, N_PASSED, N_OFF, N_RES, LOCK_K,
 ORIGIN, BUSY_N, WAS_ADMITTED, LEG_FROM) = range(14)
# columns of ProtocolState.times [s]
(WAITING_SINCE, RETRY_AT, LAST_CLAIM, LAST_REPLY, LOCK_AT, ORIGIN_AT, BUSY_UNTIL,
 LOCK_LEN, CHAIN_AT, CHASE_AT) = range(10)
REFUSED, GAVE_UP = 1, 2
"""ProtocolState.refused codes: refused by the curve; given up on (`RobotProtocol.gave_up`)"""
PROTOCOL_CODES = ("paper", "short", "safe")
"""icfg[C_PROTOCOL] values"""
# message types (curve_env.spaces.MsgType)
MSG_NONE, MSG_REQUEST, MSG_REPLY, MSG_RING, MSG_CLAIM = range(5)


class ProtocolState:
    """The memory of every robot's admission protocol (`baselines.admission.RobotProtocol`) as
    arrays indexed by uid, for `protocol_step`.

    ints (U, 14): known, waiting for a reply, its j, its curve, retry pending, outbox length,
    passed entries (safe: queued requesters), off_curve entries, reservations; safe: locked
    for, started that pass, busy answers; admitted at the last step; safe: the robot a one-leg
    token came from (-1 none).
    times (U, 10) [s]: waiting since, retry at, last claim, last reply, locked at, pass started,
    no request before (safe), how long the lock holds (safe), saw its ring is not a loop (safe),
    learned its ring has two gaps out of reach (safe). refused (U, C): curve c refused the robot (REFUSED) or, protocol
    safe, the robot gave it up after BUSY_GIVE_UP busy answers (GAVE_UP), else 0. outbox (U, Q, 6): queued
    messages (type, to, uid_k, uid_j, b0, b1), first out first. passed (U, P, 2) with times
    passed_t (U, P) [s]: (uid_k, uid_j) passed on with m = 0; protocol safe: (uid_k, 0) of the
    requesters queued for the running pass (`RobotProtocol.queued`). off (U, F) with off_t (U, F) [s]:
    robots that replied "not on the curve". res (U, R, 4): reservations (uid_k, gap0 [m], ahead,
    until [s]). `RobotProtocol.originated` is not kept: it is written and expired, never read.
    The capacities Q, P, F, R grow when a robot could overflow one this step.
    """

    def __init__(self, size: int, n_curves: int, capacity: int = 8) -> None:
        self.ints = np.zeros((size, 14), dtype=np.int64)
        self.times = np.zeros((size, 10))
        self.refused = np.zeros((size, max(n_curves, 1)), dtype=np.int8)
        self.outbox = np.zeros((size, capacity, 6), dtype=np.int64)
        self.passed = np.zeros((size, capacity, 2), dtype=np.int64)
        self.passed_t = np.zeros((size, capacity))
        self.off = np.zeros((size, capacity), dtype=np.int64)
        self.off_t = np.zeros((size, capacity))
        self.res = np.zeros((size, capacity, 4))

    @property
    def size(self) -> int:
        return int(self.ints.shape[0])

    def grow(self, size: int = 0, capacity: int = 0) -> None:
        """Room for uids below `size` and `capacity` entries per list (new entries zero)."""
        rows = max(size - self.size, 0)
        for name, value in vars(self).items():
            pad = [(0, rows)] + [(0, 0)] * (value.ndim - 1)
            if name not in ("ints", "times", "refused") and capacity > value.shape[1]:
                pad[1] = (0, capacity - value.shape[1])
            setattr(self, name, np.pad(value, pad))

    @property
    def capacity(self) -> int:
        return int(self.outbox.shape[1])

    def uids(self) -> NDArray[np.int64]:
        """uids of the robots with protocol memory."""
        return np.flatnonzero(self.ints[:, KNOWN])


def offsets(layout) -> NDArray[np.int64]:
    """Start indices of the observation fields the kernels read, in `_FIELDS` order."""
    return np.array([layout[f].start for f in _FIELDS], dtype=np.int64)


_FIELDS = ("velocity", "curve_distance", "curve_point", "curve_tangent", "curve_curvature",
           "desired_speed", "spacing", "ring_gap", "ring_uid", "preview", "neighbours", "curves",
           "status", "inbox", "implicit_f", "implicit_grad")
(_VEL, _DIST, _CP, _TAN, _KAPPA, _DESIRED, _SPACING, _GAP, _RING, _PREVIEW, _NB, _CURVES,
 _STATUS, _INBOX, _FIELD_F, _FIELD_GRAD) = range(len(_FIELDS))
# icfg: integer configuration of the kernels
(C_NB, C_PREVIEW, C_CURVES, C_CURVE_SLOTS, C_UID, C_INBOX, C_LAW, C_DYNAMICS, C_UNIT,
 C_HOLONOMIC, C_FEEDFORWARD, C_PROTOCOL, C_OWN_FIELD, C_REPEATS) = range(14)
# fcfg: gains, limits and protocol settings (SI units)
(F_K, F_K_U, F_K_R, F_B, F_OMEGA, F_D_S, F_YIELD, F_STANDOFF, F_CLEAR_DISTANCE, F_LOOKAHEAD,
 F_NOMINAL_SPEED, F_TOP_SPEED, F_DT, F_MAX_SPEED, F_MAX_OMEGA, F_HALF_AXLE, F_MAX_ACCEL,
 F_CLAIM_TOLERANCE, F_GAP_MARGIN, F_REPLY_TIMEOUT, F_RESERVE_TIMEOUT, F_CLAIM_RETRY,
 F_REQUEST_RANGE, F_RETRY_AFTER, F_HOP_TIMEOUT, F_COMM_RADIUS, F_SLIDE_SPEED, F_CHASE) = range(28)


def config(policy) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64]]:
    """(icfg, fcfg, bins) of the kernels for a `ReferencePolicy` (its preset, robot, layout,
    codec); bins: the encoded target curve -1.. and uid -1.. (`ActionCodec` bin centres)."""
    p, L, robot = policy.preset, policy.layout, policy.robot
    icfg = np.zeros(14, dtype=np.int64)
    icfg[[C_NB, C_PREVIEW, C_CURVES, C_CURVE_SLOTS, C_UID, C_INBOX]] = (
        L.n_neighbours, L.n_preview, policy.n_curves, policy.codec.n_curves,
        policy.codec.max_robots + 1, L.n_inbox)
    icfg[C_LAW] = ("parametric", "implicit").index(p.law)
    icfg[C_DYNAMICS] = ("velocity", "acceleration").index(p.dynamics)
    icfg[C_UNIT] = ("points", "m", "speed").index(p.omega_unit)
    icfg[C_HOLONOMIC] = policy.actuation == "holonomic"
    icfg[C_FEEDFORWARD] = bool(p.turn_feedforward)
    icfg[C_PROTOCOL] = PROTOCOL_CODES.index(p.protocol or "safe")
    icfg[C_OWN_FIELD] = p.implicit_field == "f"
    icfg[C_REPEATS] = p.repeats if (p.protocol or "safe") == "safe" and p.repeats else 1
    fcfg = np.array([
        p.K, p.K_u, p.K_r, p.b, p.omega, p.d_s, p.yield_distance, p.standoff, p.clear_distance,
        p.lookahead, policy.nominal_speed, policy.top_speed, policy.dt, robot.max_speed,
        robot.max_omega, 0.5 * robot.axle_length, robot.max_accel, policy.claim_tolerance,
        p.gap_margin, p.reply_timeout, p.reserve_timeout, p.claim_retry, p.request_range,
        p.retry_after, p.hop_timeout, policy.comm_radius, p.slide_speed, p.chase_speed],
        dtype=np.float64)
    codec = policy.codec
    bins = np.concatenate((codec.bin_centres(codec.n_curves + 1),
                           codec.bin_centres(codec.max_robots + 1)))
    return icfg, fcfg, bins


@numba.njit(cache=True)
def _send_at(outbox, ints, u, pos, kind, to, k, j, b0, b1):
    """Put a message at position pos of robot u's outbox, the later ones one place back (a
    safe-protocol answer overtakes queued messages)."""
    n = ints[u, OUT_N]
    for i in range(n, pos, -1):
        for c in range(6):
            outbox[u, i, c] = outbox[u, i - 1, c]
    outbox[u, pos, 0] = kind
    outbox[u, pos, 1] = to
    outbox[u, pos, 2] = k
    outbox[u, pos, 3] = j
    outbox[u, pos, 4] = b0
    outbox[u, pos, 5] = b1
    ints[u, OUT_N] = n + 1


@numba.njit(cache=True)
def _send(outbox, ints, u, kind, to, k, j, b0, b1):
    """Append a message to robot u's outbox."""
    _send_at(outbox, ints, u, ints[u, OUT_N], kind, to, k, j, b0, b1)


@numba.njit(cache=True)
def _send_count(outbox, ints, u, rep, kind, to, k, j, b0, b1):
    """RobotProtocol._send_count: append a ring message or a reply rep times
    (`Preset.repeats`)."""
    for _ in range(rep):
        _send_at(outbox, ints, u, ints[u, OUT_N], kind, to, k, j, b0, b1)


@numba.njit(cache=True)
def _reachable(o, o_nb, n_nb, me, uid, comm_radius, ahead, gap_a, gap_b):
    """RobotProtocol._reachable: ring neighbour uid within radio range (arc gap or slots)."""
    if uid < 0 or uid == me:
        return False
    if (gap_a if uid == ahead else gap_b) <= comm_radius:
        return True
    return _in_slots(o, o_nb, n_nb, uid, comm_radius)


@numba.njit(cache=True)
def _in_slots(o, o_nb, n_nb, uid, radius):
    """Whether robot uid is in the neighbour slots of observation row o within radius [m]."""
    for s in range(n_nb):
        q = o_nb + 8 * s
        if (np.float64(o[q]) > 0.5 and np.rint(np.float64(o[q + 5])) == uid
                and math.hypot(np.float64(o[q + 1]), np.float64(o[q + 2])) <= radius):
            return True
    return False


@numba.njit(cache=True)
def _answer(outbox, ints, times, queue, u, k, me, n, n_cap, now, hop, rep):
    """RobotProtocol._answer: grants to k and the queued requesters from the ring's n < N (as
    many as fit within N and arrive within j's lock), [1, 0] to k twice if n >= N, else
    [0, 1]; each rep times, a refusal max(2, rep) times."""
    places = n_cap - n if n >= 0 else 0
    refused = n >= n_cap
    allowed = 0
    if n >= 0:  # RobotProtocol._grants_allowed
        allowed = max(int((times[u, LOCK_LEN] - (now - times[u, LOCK_AT])) / hop + 1e-9), 0)
    n_queued = ints[u, N_PASSED]
    n_grants = min(1 + n_queued, places, allowed)
    # the bus drops a copy after a delivered one as malformed
    copies = max(2, rep) if refused else rep
    for pos in range(copies):
        _send_at(outbox, ints, u, pos, MSG_REPLY, k, k, me,
                 1 if (n_grants > 0 or refused) else 0, 0 if refused else 1)
    for i in range(1, 1 + n_queued):
        q = queue[u, i - 1, 0]
        if i < n_grants:
            for c in range(rep):
                _send_at(outbox, ints, u, i * rep + c, MSG_REPLY, q, q, me, 1, 1)
        else:
            _send_count(outbox, ints, u, rep, MSG_REPLY, q, q, me, 0, 1)
    ints[u, N_PASSED] = 0
    ints[u, ORIGIN] = 0
    if n_grants <= 0:
        ints[u, LOCK_K] = -1
        times[u, LOCK_AT] = -1e9


@numba.njit(cache=True)
def _pop(outbox, ints, u, msg, r):
    """RobotProtocol._pop into msg[r] (none if the outbox is empty)."""
    n = ints[u, OUT_N]
    if n == 0:
        msg[r, 0] = MSG_NONE
        msg[r, 1] = -1
        msg[r, 2] = -1
        msg[r, 3] = -1
        msg[r, 4] = 0
        msg[r, 5] = 0
        return
    for c in range(6):
        msg[r, c] = outbox[u, 0, c]
    for i in range(n - 1):
        for c in range(6):
            outbox[u, i, c] = outbox[u, i + 1, c]
    ints[u, OUT_N] = n - 1


@numba.njit(cache=True)
def _free(gap, u_d, n_res, margin):
    return gap - u_d * n_res > u_d * (1.0 + margin)


@numba.njit(cache=True)
def _reserve(res, ints, u, k, gap, ahead, until):
    i = ints[u, N_RES]
    res[u, i, 0] = k
    res[u, i, 1] = gap
    res[u, i, 2] = 1.0 if ahead else 0.0
    res[u, i, 3] = until
    ints[u, N_RES] = i + 1


@numba.njit(cache=True)
def _target_curve(refused, u, n_curves):
    """RobotProtocol.target_curve: the first curve not refused, else the first given up on, -1."""
    for c in range(n_curves):
        if refused[u, c] == 0:
            return c
    for c in range(n_curves):
        if refused[u, c] == GAVE_UP:
            return c
    return -1


@numba.njit(cache=True)
def _admitted_near(o, o_nb, n_nb, curve, radius, skip, n_skip, entry, px, py, tx, ty, bend):
    """RobotProtocol._admitted_near: uid of the nearest admitted robot of `curve` within
    radius, not among skip[:n_skip], -1 if none; `entry`: only beside the entry point (px, py)
    with tangent (tx, ty), robot frame."""
    nearest, nearest_d = -1, np.inf
    for s in range(n_nb):
        q = o_nb + 8 * s
        if entry:
            rx = np.float64(o[q + 1]) - px
            ry = np.float64(o[q + 2]) - py
            along = rx * tx + ry * ty
            if abs(rx * ty - ry * tx) > ENTRY_OFFSET + bend * along * along or abs(along) > radius:
                continue
        if (np.float64(o[q]) > 0.5 and np.float64(o[q + 7]) > 0.5
                and np.rint(np.float64(o[q + 6])) == curve):
            d = math.hypot(np.float64(o[q + 1]), np.float64(o[q + 2]))
            if d <= radius:
                uid = np.int64(np.rint(np.float64(o[q + 5])))
                skipped = False
                for i in range(n_skip):
                    if skip[i] == uid:
                        skipped = True
                if not skipped and (nearest < 0 or d < nearest_d):
                    nearest, nearest_d = uid, d
    return nearest


@numba.njit(cache=True)
def _locked(ints, times, u, now):
    """RobotProtocol._locked: robot u's own pass runs, or its last lock still holds at now [s]."""
    return ints[u, ORIGIN] != 0 or now - times[u, LOCK_AT] < times[u, LOCK_LEN]


@numba.njit(cache=True)
def _lock(ints, times, u, k, now, length):
    """Lock robot u for k's pass from now for `length` [s]."""
    ints[u, LOCK_K] = k
    times[u, LOCK_AT] = now
    times[u, LOCK_LEN] = length


@numba.njit(cache=True)
def _start_pass(ints, times, u, now):
    """Robot u starts its own pass (RobotProtocol.origin_at = now [s])."""
    ints[u, ORIGIN] = 1
    times[u, ORIGIN_AT] = now


@numba.njit(cache=True)
def _add_passed(ints, passed, passed_t, u, k, j, now):
    """Append (k, j) at now [s] to robot u's passed list (protocol safe: the queue, j = 0)."""
    i = ints[u, N_PASSED]
    passed[u, i, 0] = k
    passed[u, i, 1] = j
    passed_t[u, i] = now
    ints[u, N_PASSED] = i + 1


@numba.njit(cache=True)
def safe_request(o, o_nb, n_nb, ints, times, outbox, passed, passed_t, u, k, admitted, distance,
                 claim_tol, ahead, behind, gap_a, gap_b, n_cap, loop_time, leg_time, now, hop,
                 comm_radius, rep):
    """RobotProtocol._safe_request: admitted robot u answers k's REQUEST (protocol safe).

    Off the curve (|distance| > claim_tol [m]): [0, 0]. Locked: queue k for the running pass,
    else busy [0, 1]. The higher uid of a ring of two: busy (rep > 1: only with the other out
    of reach, else a loop). Each message rep times (`Preset.repeats`). Otherwise lock and count: alone,
    n = 1; a ring of two out of reach, n = 2; both neighbours in reach (gaps [m] within
    comm_radius [m]), a loop token ahead, unless the ring was seen not to be a loop within
    CHAIN_MEMORY (busy, no lock); one in reach, a leg token towards it; none, busy.
    loop_time, leg_time, now, hop [s]."""
    if not admitted or abs(distance) > claim_tol:
        _send_count(outbox, ints, u, rep, MSG_REPLY, k, k, u, 0, 0)
        return
    if _locked(ints, times, u, now):
        queued = False
        for i in range(ints[u, N_PASSED]):
            if passed[u, i, 0] == k:
                queued = True
        if (ints[u, ORIGIN] != 0 and k != ints[u, LOCK_K] and not queued
                and ints[u, N_PASSED] < n_cap - 1):
            _add_passed(ints, passed, passed_t, u, k, 0, now)
        else:
            _send_count(outbox, ints, u, rep, MSG_REPLY, k, k, u, 0, 1)
        return
    if (ahead >= 0 and ahead == behind and u > ahead and not (
            rep > 1 and _reachable(o, o_nb, n_nb, u, ahead, comm_radius, ahead, gap_a, gap_b))):
        # a ring of two: the lower uid counts it without a pass; with copies the higher a loop
        _send_count(outbox, ints, u, rep, MSG_REPLY, k, k, u, 0, 1)
        return
    _lock(ints, times, u, k, now, loop_time)
    if ahead < 0 or ahead == u:
        _answer(outbox, ints, times, passed, u, k, u, 1, n_cap, now, hop, rep)
        return
    reach_a = _reachable(o, o_nb, n_nb, u, ahead, comm_radius, ahead, gap_a, gap_b)
    reach_b = reach_a
    if ahead != behind:
        reach_b = _reachable(o, o_nb, n_nb, u, behind, comm_radius, ahead, gap_a, gap_b)
    if reach_a and reach_b and now - times[u, CHAIN_AT] < CHAIN_MEMORY:
        ints[u, LOCK_K] = -1  # a loop that would not close: busy, no pass, no lock
        times[u, LOCK_AT] = -1e9
        _send_count(outbox, ints, u, rep, MSG_REPLY, k, k, u, 0, 1)
    elif reach_a and reach_b:
        _start_pass(ints, times, u, now)
        _send_count(outbox, ints, u, rep, MSG_RING, ahead, k, 0, 0, 0)
    elif ahead == behind:  # a ring of two out of each other's reach: n = 2
        _answer(outbox, ints, times, passed, u, k, u, 2, n_cap, now, hop, rep)
    elif reach_a or reach_b:  # one leg away from the gap out of reach
        _start_pass(ints, times, u, now)
        times[u, LOCK_LEN] = leg_time
        if reach_a:
            _send_count(outbox, ints, u, rep, MSG_RING, ahead, k, behind, 0, 1)
        else:
            _send_count(outbox, ints, u, rep, MSG_RING, behind, k, ahead, 0, 1)
    else:  # both gaps out of reach: no loop, no leg, no count
        times[u, CHASE_AT] = now  # (and so two gaps out of reach)
        _answer(outbox, ints, times, passed, u, k, u, -1, n_cap, now, hop, rep)


@numba.njit(cache=True)
def safe_leg_back(ints, times, outbox, passed, u, k, c, found, admitted, n_cap, now, hop, rep):
    """RobotProtocol._leg_back: a leg's token on its way back, RING [k, c, 1, found].

    At j, the pass's origin: answer k for n = c + 1 robots (exact if found, else a lower bound,
    enough only to refuse). Elsewhere: pass RING [k, c + 1, 1, found] to the robot the token
    came from. now, hop [s]."""
    if not admitted:
        return
    if ints[u, ORIGIN] != 0 and k == ints[u, LOCK_K]:
        if not found:  # the leg ended at a second gap out of reach
            times[u, CHASE_AT] = now
        n = c + 1
        _answer(outbox, ints, times, passed, u, k, u, n if (found or n >= n_cap) else -1, n_cap,
                now, hop, rep)
        return
    if ints[u, LOCK_K] != k or ints[u, LEG_FROM] < 0:
        return
    if not found:
        times[u, CHASE_AT] = now
    _send_count(outbox, ints, u, rep, MSG_RING, ints[u, LEG_FROM], k, c + 1, 1, 1 if found else 0)
    ints[u, LEG_FROM] = -1


@numba.njit(cache=True)
def safe_leg_out(o, o_nb, n_nb, ints, times, outbox, passed, u, sender, k, find, admitted, ahead,
                 behind, gap_a, gap_b, n_cap, leg_time, now, hop, comm_radius, rep):
    """RobotProtocol._leg_out: a leg's token RING [k, find, 0, 1] from a ring neighbour.

    At j: the ring changed, busy. Locked, or from neither neighbour: drop it. Else lock for
    leg_time [s], remember the ring is not a loop, and pass it on away from the sender if that
    robot is in reach and u is not `find`, else send it back, RING [k, 1, 1, u == find].
    Gaps [m] and comm_radius [m] decide the reach; now, hop [s]."""
    if not admitted:
        return
    if ints[u, ORIGIN] != 0 and k == ints[u, LOCK_K]:
        _answer(outbox, ints, times, passed, u, k, u, -1, n_cap, now, hop, rep)
        return
    if _locked(ints, times, u, now) or (sender != ahead and sender != behind):
        return
    nxt = behind if sender == ahead else ahead
    _lock(ints, times, u, k, now, leg_time)
    times[u, CHAIN_AT] = now
    ints[u, LEG_FROM] = sender
    if (u != find and nxt != sender
            and _reachable(o, o_nb, n_nb, u, nxt, comm_radius, ahead, gap_a, gap_b)):
        _send_count(outbox, ints, u, rep, MSG_RING, nxt, k, find, 0, 1)
    else:
        _send_count(outbox, ints, u, rep, MSG_RING, sender, k, 1, 1, 1 if u == find else 0)
        ints[u, LEG_FROM] = -1
        if u != find:  # a second gap out of reach, beside u
            times[u, CHASE_AT] = now


@numba.njit(cache=True)
def safe_loop_ring(o, o_nb, n_nb, ints, times, outbox, passed, u, sender, k, hops, admitted,
                   ahead, behind, gap_a, gap_b, n_cap, loop_time, now, hop, comm_radius, rep):
    """RobotProtocol._safe_ring: a loop's token RING [k, hops, 0, 0].

    At j: back round the whole ring from behind, answer k for n = hops + 1, else (the ring
    changed) busy. Elsewhere: locked, not from behind, or the robot ahead out of reach (gaps
    [m], comm_radius [m]): drop it; else lock for loop_time [s] and pass RING [k, hops + 1, 0,
    0] ahead. now, hop [s]."""
    if not admitted:
        return
    if ints[u, ORIGIN] != 0 and k == ints[u, LOCK_K]:
        _answer(outbox, ints, times, passed, u, k, u, hops + 1 if sender == behind else -1,
                n_cap, now, hop, rep)
        return
    if (_locked(ints, times, u, now) or sender != behind
            or not _reachable(o, o_nb, n_nb, u, ahead, comm_radius, ahead, gap_a, gap_b)):
        return
    _lock(ints, times, u, k, now, loop_time)
    _send_count(outbox, ints, u, rep, MSG_RING, ahead, k, hops + 1, 0, 0)


@numba.njit(cache=True)
def algorithm_1_request(ints, outbox, res, u, k, admitted, distance, claim_tol, spacing, gap_a,
                        gap_b, margin, short, ahead, reserve_until):
    """RobotProtocol._on_request, Algorithm 1: admitted robot u answers k's REQUEST.

    Off the curve (|distance| > claim_tol [m]): [0, 0]. Both ring gaps [m] free (more than
    u_d = spacing [m] times 1 + margin after the reservations; protocol short: either): reserve
    until reserve_until [s] and grant [1, 1]. Alone on the curve: refuse [1, 0]. Else RING
    [k, u, 0] to the robot ahead."""
    if not admitted or abs(distance) > claim_tol:
        _send(outbox, ints, u, MSG_REPLY, k, k, u, 0, 0)
        return
    free_a = _free(gap_a, spacing, ints[u, N_RES], margin)
    free_b = _free(gap_b, spacing, ints[u, N_RES], margin)
    if (free_a and free_b) or (short and (free_a or free_b)):
        _reserve(res, ints, u, k, min(gap_a, gap_b), False, reserve_until)
        _send(outbox, ints, u, MSG_REPLY, k, k, u, 1, 1)
        return
    if ahead < 0 or ahead == u:
        _send(outbox, ints, u, MSG_REPLY, k, k, u, 1, 0)
        return
    _send(outbox, ints, u, MSG_RING, ahead, k, u, 0, 0)


@numba.njit(cache=True)
def _back_to(o, o_nb, n_nb, j, behind, short, request_range):
    """RobotProtocol._back_to: where a RING with m = 1 goes: j when it is in the neighbour slots
    within request_range [m] (protocol short), else the robot behind."""
    if short and _in_slots(o, o_nb, n_nb, j, request_range):
        return j
    return behind


@numba.njit(cache=True)
def algorithm_2_ring(o, o_nb, n_nb, ints, outbox, passed, passed_t, res, u, k, j, m, admitted,
                     spacing, gap_a, ahead, behind, margin, short, request_range, now,
                     reserve_until):
    """RobotProtocol._on_ring, Algorithm 2: ring robot u on RING [k, j, m].

    u is j: reply [1, m] to k. m = 1: pass it back (`_back_to`). A (k, j) already passed on:
    drop it. The gap ahead [m] free (more than spacing [m] times 1 + margin after the
    reservations): reserve until reserve_until [s] and turn it back with m = 1; else remember
    (k, j) at now [s] and pass it ahead with m = 0. request_range [m]."""
    if not admitted:
        return
    if j == u:
        _send(outbox, ints, u, MSG_REPLY, k, k, u, 1, 1 if m else 0)
        return
    back = _back_to(o, o_nb, n_nb, j, behind, short, request_range)
    if m:
        if back >= 0:
            _send(outbox, ints, u, MSG_RING, back, k, j, 1, 0)
        return
    for i in range(ints[u, N_PASSED]):
        if passed[u, i, 0] == k and passed[u, i, 1] == j:
            return
    if _free(gap_a, spacing, ints[u, N_RES], margin) and back >= 0:
        _reserve(res, ints, u, k, gap_a, True, reserve_until)
        _send(outbox, ints, u, MSG_RING, back, k, j, 1, 0)
        return
    if ahead >= 0:
        _add_passed(ints, passed, passed_t, u, k, j, now)
        _send(outbox, ints, u, MSG_RING, ahead, k, j, 0, 0)


@numba.njit(cache=True)
def on_reply(ints, times, refused, offc, offc_t, capacity, u, sender, b0, b1, n_curves, now,
             hop, dt):
    """RobotProtocol._on_reply: requester u gets a REPLY [b0, b1] from sender.

    Only the asked robot's reply counts; it ends the wait (and, but for busy, starts
    claim_retry before the next request). [1, 0]: the curve refused u. [0, 1]
    (safe, busy): back off (N + 3) hop times BACKOFF_FACTORS[`_backoff_slot`(u, the step)]
    [s] and after BUSY_GIVE_UP busy answers give the curve up (if that leaves no curve neither
    refused nor given up, the other given-up curves are asked again). [0, 0]: sender is not on
    the curve, not asked for a while (off list). capacity (C,): each curve's N; now, hop, dt
    (the control step) [s]."""
    if ints[u, WAITING_FOR] != -1 and ints[u, WAITING_FOR] != sender:
        return
    c = ints[u, WAITING_CURVE]
    if c < 0:
        c = _target_curve(refused, u, n_curves)
    ints[u, WAITING] = 0
    ints[u, WAITING_FOR] = -1
    ints[u, WAITING_CURVE] = -1
    if not (b1 and not b0):  # busy: the back-off alone says when to ask again
        times[u, LAST_REPLY] = now
    if b0 and not b1 and c >= 0:
        refused[u, c] = REFUSED
    if b1 and not b0:
        nc = capacity[c] if c >= 0 else 0
        factor = BACKOFF_FACTORS[_backoff_slot(u, np.int64(np.rint(now / dt)))]
        times[u, BUSY_UNTIL] = now + (nc + 3) * hop * factor
        ints[u, BUSY_N] += 1
        if ints[u, BUSY_N] >= BUSY_GIVE_UP and c >= 0:
            refused[u, c] = GAVE_UP
            ints[u, BUSY_N] = 0
            left = False
            for g in range(n_curves):
                left = left or refused[u, g] == 0
            if not left:  # none left: the others given up, in turn
                for g in range(n_curves):
                    if g != c and refused[u, g] == GAVE_UP:
                        refused[u, g] = 0
    elif not b0:
        for i in range(ints[u, N_OFF]):
            if offc[u, i] == sender:
                offc_t[u, i] = now
                return
        i = ints[u, N_OFF]
        offc[u, i] = sender
        offc_t[u, i] = now
        ints[u, N_OFF] = i + 1


@numba.njit(cache=True)
def _backoff_slot(uid, step):
    """RobotProtocol's `backoff_slot`: index into BACKOFF_FACTORS for requester uid answered
    busy at control step `step` (a 32-bit integer hash of the two)."""
    x = (uid * HASH_UID_STRIDE + step) & HASH_MASK
    x = ((x ^ (x >> HASH_SHIFT)) * HASH_MULTIPLIER) & HASH_MASK
    x = ((x ^ (x >> HASH_SHIFT)) * HASH_MULTIPLIER) & HASH_MASK
    return (x ^ (x >> HASH_SHIFT)) % len(BACKOFF_FACTORS)


@numba.njit(cache=True)
def _expire_reservations(ints, res, u, admitted, spacing, gap_a, gap_b, ahead, behind, now):
    """Keep robot u's reservations that are in time, whose newcomer is no ring neighbour and
    whose gap [m] has not shrunk by spacing / 2 [m], while u is admitted; now [s]."""
    kept = 0
    for i in range(ints[u, N_RES]):
        gap = gap_a if res[u, i, 2] != 0.0 else min(gap_a, gap_b)
        shrunk = gap < res[u, i, 1] - 0.5 * spacing
        kk = np.int64(res[u, i, 0])
        if now < res[u, i, 3] and kk != ahead and kk != behind and not shrunk and admitted:
            for c in range(4):
                res[u, kept, c] = res[u, i, c]
            kept += 1
    ints[u, N_RES] = kept


@numba.njit(cache=True)
def _expire_passed(ints, passed, passed_t, u, now, horizon):
    """Keep robot u's passed entries younger than horizon [s] at now [s]."""
    kept = 0
    for i in range(ints[u, N_PASSED]):
        if now - passed_t[u, i] < horizon:
            passed[u, kept, 0] = passed[u, i, 0]
            passed[u, kept, 1] = passed[u, i, 1]
            passed_t[u, kept] = passed_t[u, i]
            kept += 1
    ints[u, N_PASSED] = kept


@numba.njit(cache=True)
def _reply_wait(ints, capacity, u, safe, reply_timeout, hop):
    """RobotProtocol._reply_wait: how long requester u waits for its reply [s]: reply_timeout
    [s]; protocol safe at most (max(N + 2, 2 N - 1) + 3) hop [s] for the curve asked."""
    if safe and ints[u, WAITING_CURVE] >= 0:
        wc = capacity[ints[u, WAITING_CURVE]]
        return min(reply_timeout, (max(wc + 2, 2 * wc - 1) + 3) * hop)
    return reply_timeout


@numba.njit(cache=True)
def expire(ints, times, outbox, passed, passed_t, res, capacity, u, admitted, spacing, gap_a,
           gap_b, ahead, behind, n_cap, now, reply_timeout, hop, safe, rep):
    """RobotProtocol._expire: robot u forgets what timed out at now [s].

    Reservations (`_expire_reservations`), passed entries older than reply_timeout [s], a
    request unanswered for `_reply_wait`, and (safe) its own pass still running after its lock
    time: answered busy (a loop that did not come back proves no gap: passes collide)."""
    _expire_reservations(ints, res, u, admitted, spacing, gap_a, gap_b, ahead, behind, now)
    _expire_passed(ints, passed, passed_t, u, now, reply_timeout)
    if (ints[u, WAITING] != 0
            and now - times[u, WAITING_SINCE] > _reply_wait(ints, capacity, u, safe,
                                                            reply_timeout, hop)):
        ints[u, WAITING] = 0
        ints[u, WAITING_FOR] = -1
        ints[u, WAITING_CURVE] = -1
    if ints[u, ORIGIN] != 0 and now - times[u, ORIGIN_AT] > times[u, LOCK_LEN]:
        _answer(outbox, ints, times, passed, u, ints[u, LOCK_K], u, -1, n_cap, now,
                hop, rep)  # busy: no token back


@numba.njit(cache=True)
def _expire_off_curve(ints, offc, offc_t, u, now, horizon):
    """Keep robot u's off-curve entries younger than horizon [s] at now [s]."""
    kept = 0
    for i in range(ints[u, N_OFF]):
        if now - offc_t[u, i] < horizon:
            offc[u, kept] = offc[u, i]
            offc_t[u, kept] = offc_t[u, i]
            kept += 1
    ints[u, N_OFF] = kept


@numba.njit(cache=True)
def _all_clear(o, o_curves, n_curves, clear_distance):
    """Whether every curve is at least clear_distance [m] away (its curve slot's distance)."""
    for ci in range(n_curves):
        if not (abs(np.float64(o[o_curves + 5 * ci + 1])) >= clear_distance):
            return False
    return True


@numba.njit(cache=True)
def seek(o, o_nb, o_curves, n_nb, n_curves, ints, times, refused, outbox, offc, offc_t, msg, r,
         u, obs_target, distance, cpx, cpy, tx, ty, kappa, now, claim_tol, claim_retry,
         reply_timeout, request_range, retry_after, clear_distance, safe):
    """RobotProtocol._seek: what requester u (row r) does: returns (target curve, mode) and
    writes its message to msg[r].

    Refused by every curve: move clear_distance [m] off every curve and stop, retry after
    retry_after [s]. The observation on another curve: hold. Waiting for a reply: hold. An
    admitted robot of the target within request_range [m] (safe: beside the entry point, the
    closest point (cpx, cpy) [m] with tangent (tx, ty), robot frame, and curvature kappa
    [1/m] there), no message queued,
    claim_retry [s] since the last reply and no busy back-off: REQUEST it and hold. Another
    admitted robot in sight, or (safe) a claim within reply_timeout [s]: hold (safe: slide).
    On the curve (|distance| < 0.8 claim_tol [m]) with nothing queued: CLAIM it every
    claim_retry [s]; else approach. now [s]. The arrays are passed, not the observation's
    offsets or the config: each array argument costs this per-robot call a reference count."""
    if ints[u, RETRY] != 0 and now >= times[u, RETRY_AT]:
        refused[u, :] = 0
        ints[u, RETRY] = 0
    c = _target_curve(refused, u, n_curves)
    if c < 0:
        if ints[u, RETRY] == 0:
            ints[u, RETRY] = 1
            times[u, RETRY_AT] = now + retry_after
        clear = _all_clear(o, o_curves, n_curves, clear_distance)
        _pop(outbox, ints, u, msg, r)
        return -1, STOP if clear else CLEAR
    if obs_target != c:
        _pop(outbox, ints, u, msg, r)
        return c, HOLD
    _pop(outbox, ints, u, msg, r)
    _expire_off_curve(ints, offc, offc_t, u, now, reply_timeout)
    if ints[u, WAITING] != 0:
        return c, HOLD
    none = msg[r, 0] == MSG_NONE
    j = _admitted_near(o, o_nb, n_nb, c, request_range, offc[u], ints[u, N_OFF], safe, cpx, cpy,
                       tx, ty, 0.5 * abs(kappa))
    if (j >= 0 and none and now - times[u, LAST_REPLY] >= claim_retry
            and now >= times[u, BUSY_UNTIL]):
        ints[u, WAITING] = 1
        times[u, WAITING_SINCE] = now
        ints[u, WAITING_FOR] = j
        ints[u, WAITING_CURVE] = c
        msg[r, 0] = MSG_REQUEST
        msg[r, 1] = j
        msg[r, 2] = u
        return c, HOLD
    if _admitted_near(o, o_nb, n_nb, c, np.inf, offc[u], 0, False, 0.0, 0.0, 1.0, 0.0,
                      0.0) >= 0:
        return c, SLIDE if safe else HOLD
    if safe and now - times[u, LAST_CLAIM] < reply_timeout:
        return c, SLIDE
    if abs(distance) < 0.8 * claim_tol and none and now - times[u, LAST_CLAIM] >= claim_retry:
        times[u, LAST_CLAIM] = now
        msg[r, 0] = MSG_CLAIM
        return c, APPROACH
    return c, APPROACH


@numba.njit(cache=True)
def _forget_gone(uids, ints):
    """Forget the robots not in uids (gone since the last step); False if a uid is outside the
    arrays (nothing changed)."""
    for r in range(uids.shape[0]):
        if uids[r] < 0 or uids[r] >= ints.shape[0]:
            return False
    present = np.zeros(ints.shape[0], dtype=np.bool_)
    for r in range(uids.shape[0]):
        present[uids[r]] = True
    for u in range(ints.shape[0]):
        if not present[u]:
            ints[u, KNOWN] = 0
    return True


@numba.njit(cache=True)
def _fresh(ints, times, refused, u):
    """Robot u's memory as a fresh RobotProtocol's."""
    ints[u, :] = 0
    ints[u, KNOWN] = 1
    ints[u, WAITING_FOR] = -1
    ints[u, WAITING_CURVE] = -1
    ints[u, LOCK_K] = -1
    ints[u, LEG_FROM] = -1
    times[u, WAITING_SINCE] = 0.0
    times[u, RETRY_AT] = 0.0
    times[u, LAST_CLAIM] = -1e9
    times[u, LAST_REPLY] = -1e9
    times[u, LOCK_AT] = -1e9
    times[u, ORIGIN_AT] = 0.0
    times[u, LOCK_LEN] = 0.0
    times[u, BUSY_UNTIL] = -1e9
    times[u, CHAIN_AT] = -1e9
    times[u, CHASE_AT] = -1e9
    refused[u, :] = 0


@numba.njit(cache=True)
def _could_overflow(ints, u, n_inbox, cap, rep):
    """Whether robot u's step could overflow a list of capacity cap: each of n_inbox messages
    adds at most one entry to one list (rep copies to the outbox), a pass's end or timeout a
    reply to each queued requester and two more (a refusal goes twice), each rep times."""
    return (ints[u, OUT_N] + rep * (ints[u, N_PASSED] + n_inbox + 2) > cap
            or ints[u, N_PASSED] + n_inbox > cap or ints[u, N_OFF] + n_inbox > cap
            or ints[u, N_RES] + n_inbox > cap)


@numba.njit(cache=True)
def protocol_step(obs, uids, now, start, off, icfg, fcfg, capacity, ints, times, refused, outbox,
                  passed, passed_t, offc, offc_t, res, mode, target, msg):
    """`RobotProtocol.step` for rows start.. of obs (n, D), writing mode (n,), target (n,) and
    msg (n, 6); capacity (C,) holds each curve's N; the memory is the `ProtocolState` arrays.
    Each inbox message goes to the rule it is for (`safe_request`, `safe_leg_back`,
    `safe_leg_out`, `safe_loop_ring`, `algorithm_1_request`, `algorithm_2_ring`, `on_reply`),
    then `expire`, then an admitted robot tracks its curve and the others `seek`. Returns -1
    when done, the row whose step could overflow a capacity (nothing of that row changed: grow
    and call again from it), or -2 if a uid is outside the arrays (nothing changed)."""
    # field offsets as locals: loads from `off` inside the loops are not hoisted
    o_dist = off[_DIST]
    o_spacing = off[_SPACING]
    o_gap = off[_GAP]
    o_ring = off[_RING]
    o_nb = off[_NB]
    o_status = off[_STATUS]
    o_inbox = off[_INBOX]
    o_curves = off[_CURVES]
    o_cp = off[_CP]
    o_tan = off[_TAN]
    n = obs.shape[0]
    n_nb, n_curves, n_inbox = icfg[C_NB], icfg[C_CURVES], icfg[C_INBOX]
    cap = outbox.shape[1]
    claim_tol = fcfg[F_CLAIM_TOLERANCE]
    margin = fcfg[F_GAP_MARGIN]
    reply_timeout = fcfg[F_REPLY_TIMEOUT]
    request_range = fcfg[F_REQUEST_RANGE]
    claim_retry = fcfg[F_CLAIM_RETRY]
    retry_after = fcfg[F_RETRY_AFTER]
    clear_distance = fcfg[F_CLEAR_DISTANCE]
    reserve_until = now + fcfg[F_RESERVE_TIMEOUT]
    short = icfg[C_PROTOCOL] == 1
    safe = icfg[C_PROTOCOL] == 2
    hop = fcfg[F_HOP_TIMEOUT]
    rep = icfg[C_REPEATS]
    dt = fcfg[F_DT]
    comm_radius = fcfg[F_COMM_RADIUS]
    if start == 0 and not _forget_gone(uids[:n], ints):
        return -2
    for r in range(start, n):
        o = obs[r]
        u = uids[r]
        if ints[u, KNOWN] == 0:
            _fresh(ints, times, refused, u)
        if _could_overflow(ints, u, n_inbox, cap, rep):
            return r
        admitted = np.float64(o[o_status]) > 0.5
        assigned = np.int64(np.rint(np.float64(o[o_status + 3])))
        obs_target = np.int64(np.rint(np.float64(o[o_status + 2])))
        distance = np.float64(o[o_dist])
        spacing = np.float64(o[o_spacing])
        gap_a = np.float64(o[o_gap])
        gap_b = np.float64(o[o_gap + 1])
        ahead = np.int64(np.rint(np.float64(o[o_ring])))
        behind = np.int64(np.rint(np.float64(o[o_ring + 1])))
        n_cap = capacity[min(max(assigned, 0), capacity.shape[0] - 1)]  # N of the own curve
        loop_time = (n_cap + 2) * hop  # RobotProtocol._lock_time
        leg_time = (2 * n_cap - 1) * hop  # RobotProtocol._leg_time
        if safe and admitted and ints[u, WAS_ADMITTED] == 0:  # a newcomer: no pass for a while
            _lock(ints, times, u, -1, now, max(loop_time, leg_time))
        ints[u, WAS_ADMITTED] = 1 if admitted else 0
        for b in range(n_inbox):
            q = o_inbox + 7 * b
            if np.float64(o[q]) < 0.5:
                continue
            kind = np.int64(np.rint(np.float64(o[q + 1])))
            sender = np.int64(np.rint(np.float64(o[q + 2])))
            k = np.int64(np.rint(np.float64(o[q + 3])))
            j = np.int64(np.rint(np.float64(o[q + 4])))
            b0 = np.float64(o[q + 5]) > 0.5
            b1 = np.float64(o[q + 6]) > 0.5
            if safe and kind == MSG_REQUEST:
                safe_request(o, o_nb, n_nb, ints, times, outbox, passed, passed_t, u, k,
                             admitted, distance, claim_tol, ahead, behind, gap_a, gap_b, n_cap,
                             loop_time, leg_time, now, hop, comm_radius, rep)
            elif safe and kind == MSG_RING and b0:
                safe_leg_back(ints, times, outbox, passed, u, k, j, b1, admitted, n_cap, now,
                              hop, rep)
            elif safe and kind == MSG_RING and b1:
                safe_leg_out(o, o_nb, n_nb, ints, times, outbox, passed, u, sender, k, j,
                             admitted, ahead, behind, gap_a, gap_b, n_cap, leg_time, now, hop,
                             comm_radius, rep)
            elif safe and kind == MSG_RING:
                safe_loop_ring(o, o_nb, n_nb, ints, times, outbox, passed, u, sender, k, j,
                               admitted, ahead, behind, gap_a, gap_b, n_cap, loop_time, now,
                               hop, comm_radius, rep)
            elif kind == MSG_REQUEST:
                algorithm_1_request(ints, outbox, res, u, k, admitted, distance, claim_tol,
                                    spacing, gap_a, gap_b, margin, short, ahead, reserve_until)
            elif kind == MSG_RING:
                algorithm_2_ring(o, o_nb, n_nb, ints, outbox, passed, passed_t, res, u, k, j, b0,
                                 admitted, spacing, gap_a, ahead, behind, margin, short,
                                 request_range, now, reserve_until)
            elif kind == MSG_REPLY:
                on_reply(ints, times, refused, offc, offc_t, capacity, u, sender, b0, b1,
                         n_curves, now, hop, dt)
        if (ints[u, N_RES] != 0 or ints[u, N_PASSED] != 0 or ints[u, WAITING] != 0
                or ints[u, ORIGIN] != 0):  # else nothing to expire: skip the call's cost
            expire(ints, times, outbox, passed, passed_t, res, capacity, u, admitted, spacing,
                   gap_a, gap_b, ahead, behind, n_cap, now, reply_timeout, hop, safe, rep)
        if admitted:
            refused[u, :] = 0
            ints[u, WAITING] = 0
            ints[u, RETRY] = 0
            target[r] = assigned
            mode[r] = TRACK
            _pop(outbox, ints, u, msg, r)
        else:
            target[r], mode[r] = seek(
                o, o_nb, o_curves, n_nb, n_curves, ints, times, refused, outbox, offc, offc_t, msg,
                r, u, obs_target, distance, np.float64(o[o_cp]), np.float64(o[o_cp + 1]),
                np.float64(o[o_tan]), np.float64(o[o_tan + 1]), np.float64(o[off[_KAPPA]]),
                now, claim_tol, claim_retry,
                reply_timeout, request_range, retry_after, clear_distance, safe)
    return -1


@numba.njit(cache=True)
def _outward_normal(cpx, cpy, dist, tx, ty):  # pragma: no cover
    """`controller.outward_normal` of one robot: the unit normal pointing out of the enclosed
    region, from the closest point (cpx, cpy) relative to the robot [m], the signed distance
    `dist` [m] and the unit tangent (tx, ty); on the curve, the tangent turned right."""
    norm = math.hypot(cpx, cpy)
    sgn = (1.0 if dist > 0.0 else (-1.0 if dist < 0.0 else 0.0)) / max(norm, 1e-12)
    if norm > 1e-6 and dist != 0.0:
        return -cpx * sgn, -cpy * sgn
    return ty, -tx


@numba.njit(cache=True)
def motion_actions(obs, uids, now, mode, target, msg, off, icfg, fcfg, bins, curve_info,
                   preview_arc, times):
    """(n, 9) float32 actions: `ReferencePolicy.motion` and `_encode` for each row (robots
    `uids` (n,), time `now` [s]; `times` the robots' `ProtocolState.times`: gap closing acts
    for CHASE_WINDOW after CHASE_AT).

    msg (n, 6) int64: message type, to, uid_k, uid_j, b0, b1. icfg, fcfg, bins: `config` (law 0
    parametric / 1 implicit; dynamics 0 velocity / 1 acceleration; unit 0 points / 1 m /
    2 speed). curve_info (C, 3): `ReferencePolicy.curve_info` (point spacing [m], travel sign,
    has a field f of its own)."""
    n_nb, n_preview, n_curves = icfg[C_NB], icfg[C_PREVIEW], icfg[C_CURVES]
    n_curve_slots, n_uid = icfg[C_CURVE_SLOTS], icfg[C_UID]
    law, dynamics, unit = icfg[C_LAW], icfg[C_DYNAMICS], icfg[C_UNIT]
    holonomic, feedforward = icfg[C_HOLONOMIC] != 0, icfg[C_FEEDFORWARD] != 0
    own_field = icfg[C_OWN_FIELD] != 0
    K, K_u, K_r, b, omega = fcfg[F_K], fcfg[F_K_U], fcfg[F_K_R], fcfg[F_B], fcfg[F_OMEGA]
    d_s, yield_distance, standoff = fcfg[F_D_S], fcfg[F_YIELD], fcfg[F_STANDOFF]
    slide_speed, chase_speed, comm_radius = fcfg[F_SLIDE_SPEED], fcfg[F_CHASE], fcfg[F_COMM_RADIUS]
    clear_distance, lookahead = fcfg[F_CLEAR_DISTANCE], fcfg[F_LOOKAHEAD]
    nominal_speed, top_speed, dt = fcfg[F_NOMINAL_SPEED], fcfg[F_TOP_SPEED], fcfg[F_DT]
    max_speed, max_omega = fcfg[F_MAX_SPEED], fcfg[F_MAX_OMEGA]
    half_axle, max_accel = fcfg[F_HALF_AXLE], fcfg[F_MAX_ACCEL]
    # field offsets as locals: loads from `off` inside the loops are not hoisted
    o_vel = off[_VEL]
    o_dist = off[_DIST]
    o_cp = off[_CP]
    o_tan = off[_TAN]
    o_kappa = off[_KAPPA]
    o_desired = off[_DESIRED]
    o_spacing = off[_SPACING]
    o_gap = off[_GAP]
    o_ring = off[_RING]
    o_preview = off[_PREVIEW]
    o_nb = off[_NB]
    o_curves = off[_CURVES]
    o_status = off[_STATUS]
    o_field_f = off[_FIELD_F]
    o_field_grad = off[_FIELD_GRAD]
    n = obs.shape[0]
    out = np.empty((n, 9), dtype=np.float32)
    for r in range(n):
        o = obs[r]
        m = mode[r]
        vx, vy = np.float64(o[o_vel]), np.float64(o[o_vel + 1])
        dist = np.float64(o[o_dist])
        cpx, cpy = np.float64(o[o_cp]), np.float64(o[o_cp + 1])
        tx, ty = np.float64(o[o_tan]), np.float64(o[o_tan + 1])
        kappa = np.float64(o[o_kappa])
        desired = np.float64(o[o_desired])
        u_d = np.float64(o[o_spacing])
        gap_a, gap_b = np.float64(o[o_gap]), np.float64(o[o_gap + 1])
        obs_target = np.int64(np.rint(np.float64(o[o_status + 2])))
        admitted = np.float64(o[o_status]) > 0.5
        ci = min(max(obs_target, 0), n_curves - 1)
        # lookahead_arc
        if unit == 0:
            h = curve_info[ci, 0]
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
                p0x = np.float64(o[o_preview + 2 * (i - 1)])
                p0y = np.float64(o[o_preview + 2 * (i - 1) + 1])
            p1x = np.float64(o[o_preview + 2 * i])
            p1y = np.float64(o[o_preview + 2 * i + 1])
            frac = (dsc - a0) / (a1 - a0)
            ax = K * (p0x + frac * (p1x - p0x))
            ay = K * (p0y + frac * (p1y - p0y))
        else:  # implicit_attraction of the curve's own f or of the signed distance
            omega_t = K * ds
            if own_field and curve_info[ci, 2] > 0.5:
                fv = np.float64(o[o_field_f])
                gx, gy = np.float64(o[o_field_grad]), np.float64(o[o_field_grad + 1])
            else:  # outward_normal
                fv = dist
                gx, gy = _outward_normal(cpx, cpy, dist, tx, ty)
            norm = math.hypot(gx, gy)
            scale = omega_t * curve_info[ci, 1] / (norm if norm > 0.0 else np.inf)
            ax = -2.0 * K * fv * gx + scale * -gy
            ay = -2.0 * K * fv * gy + scale * gx
        # repulsion, robots not admitted keeping d_s + yield_distance from admitted ones
        frx, fry = 0.0, 0.0
        for s in range(n_nb):
            q = o_nb + 8 * s
            if not np.float64(o[q]) > 0.5:
                continue  # an empty slot adds (+-)0
            yields = (not admitted) and np.float64(o[q + 7]) > 0.5
            dsp = d_s + yield_distance * (1.0 if yields else 0.0)
            rx_, ry_ = np.float64(o[q + 1]), np.float64(o[q + 2])
            if not (abs(rx_) < dsp and abs(ry_) < dsp):
                continue  # hypot >= max(|x|, |y|) >= d_s: outside (and hypot is slow)
            d = math.hypot(rx_, ry_)
            if d < dsp:
                mag = K_r * (dsp - d) / max(d, 1e-9)
                frx += mag * rx_
                fry += mag * ry_
        frx, fry = -frx, -fry
        # spacing_force
        fqx, fqy = 0.0, 0.0
        if admitted and m == TRACK:
            push = max(u_d - gap_b, 0.0) - max(u_d - gap_a, 0.0)
            fqx, fqy = K_u * push * tx, K_u * push * ty
        if chase_speed > 0.0:  # controller.gap_closing
            speed = 0.0
            ahead = np.int64(np.rint(np.float64(o[o_ring])))
            if (admitted and m == TRACK and ahead >= 0 and ahead != uids[r]
                    and now - times[uids[r], CHASE_AT] < CHASE_WINDOW):
                slack = gap_a - CHASE_MARGIN * u_d
                if not _reachable(o, o_nb, n_nb, uids[r], ahead, comm_radius, ahead, gap_a,
                                  gap_b):
                    level = chase_level(comm_radius, gap_a)
                    speed = chase_speed * level
                elif slack > 0.0:
                    speed = min(CHASE_GAIN * slack, CHASE_FOLLOW * chase_speed)
            fqx = fqx + b * (speed * tx)
            fqy = fqy + b * (speed * ty)
        # goal
        gx_, gy_ = 0.0, 0.0
        if m == TRACK or m == APPROACH:
            gx_, gy_ = ax, ay
        elif m == HOLD or m == SLIDE:
            t = target[r]
            if t >= 0 and t != obs_target:
                q = o_curves + 5 * min(max(t, 0), n_curves - 1)
                w = abs(np.float64(o[q + 1])) - standoff
                gx_ = K * np.float64(o[q + 2]) * w
                gy_ = K * np.float64(o[q + 3]) * w
            else:  # standoff_attraction
                nx, ny = _outward_normal(cpx, cpy, dist, tx, ty)
                side = -1.0 if dist < 0.0 else 1.0
                gx_ = K * (cpx + side * standoff * nx)
                gy_ = K * (cpy + side * standoff * ny)
                if m == SLIDE:
                    gx_ = gx_ - (b * slide_speed) * tx
                    gy_ = gy_ - (b * slide_speed) * ty
        elif m == CLEAR:
            sx, sy = 0.0, 0.0
            for ci in range(n_curves):
                q = o_curves + 5 * ci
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
            accx, accy = 0.0, 0.0
            if holonomic:  # only the holonomic command uses the acceleration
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
        # bin centres from the table `config` made with these formulas (divisions are slow)
        t = target[r] + 1
        if 0 <= t <= n_curve_slots:
            out[r, 2] = bins[t]
        else:
            out[r, 2] = -1.0 + (2.0 * (target[r] + 1.0) + 1.0) / (n_curve_slots + 1)
        out[r, 3] = -1.0 + (2.0 * np.float64(msg[r, 0]) + 1.0) / 5
        for c in range(3):
            t = msg[r, 1 + c] + 1
            if 0 <= t < n_uid:
                out[r, 4 + c] = bins[n_curve_slots + 1 + t]
            else:
                out[r, 4 + c] = -1.0 + (2.0 * (msg[r, 1 + c] + 1.0) + 1.0) / n_uid
        out[r, 7] = 1.0 if msg[r, 4] else -1.0
        out[r, 8] = 1.0 if msg[r, 5] else -1.0
    return out


@numba.njit(cache=True)
def policy_step(obs, uids, now, start, off, icfg, fcfg, bins, curve_info, preview_arc, capacity,
                ints, times, refused, outbox, passed, passed_t, offc, offc_t, res, mode, target,
                msg):
    """`protocol_step` then, when it is done, `motion_actions`: (row, actions (n, 9) float32);
    row != -1: more capacity or more uids needed (actions empty), see `protocol_step`. An empty
    `uids` means each robot's own, from the status field of its observation."""
    if uids.shape[0] != obs.shape[0]:
        uids = np.empty(obs.shape[0], dtype=np.int64)
        for r in range(obs.shape[0]):
            uids[r] = np.int64(np.rint(np.float64(obs[r, off[_STATUS] + 1])))
    row = protocol_step(obs, uids, now, start, off, icfg, fcfg, capacity, ints, times, refused,
                        outbox, passed, passed_t, offc, offc_t, res, mode, target, msg)
    if row != -1:
        return row, np.empty((0, 9), dtype=np.float32)
    return row, motion_actions(obs, uids, now, mode, target, msg, off, icfg, fcfg, bins,
                               curve_info, preview_arc, times)
