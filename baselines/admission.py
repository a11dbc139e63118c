"""The logical layer (paper, Section IV): one admission state machine per robot.

Each robot runs `RobotProtocol.step` once per control step on its own observation (inbox, ring
gaps and ring neighbours, neighbour slots, curve slots) and its own memory; it returns the target
curve, the one message it sends this step (others wait in its outbox, replies and ring messages
first) and how it should move.

Requester k (not admitted)
    picks a target: the first curve, in index (preference) order, that has not refused it;
    approaches it; when an admitted robot j of that curve is in its neighbour slots within
    `request_range`, it waits at `standoff` from the curve and sends REQUEST (uid_k = k) to the
    nearest such j; the reply [1, 1] admits it, [1, 0] refuses it (next curve), [0, 0] (j is
    not on the curve yet: asked again, or another robot, after `claim_retry`, j not for
    `reply_timeout`) or no reply within `reply_timeout` (protocol 'safe': at most
    max(N + 2, 2 N - 1) h + 3 h, a pass and its messages) makes it ask again. On its target
    curve (|distance| < the claim tolerance) with no admitted robot of that curve in sight it
    sends CLAIM (protocol 'safe': a claim that did not admit it -- the curve is not empty --
    makes it wait at the standoff for `reply_timeout`, where robots of the ring pass by and can
    be asked). Refused by every
    curve, it moves at least `clear_distance` away from all curves, stops, and retries after
    `retry_after` (a leaver may have freed a place).
Admitted robot j, on REQUEST (Algorithm 1)
    not on the curve (|distance| > the claim tolerance, e.g. just admitted) -> reply [0, 0] (the
    requester asks again after `claim_retry`); both ring gaps > u_d (1 + margin) (protocol 'short': either gap) -> reply [1, 1]; otherwise
    RING [k, j, 0] to the ring neighbour ahead (alone on the curve: reply [1, 0]).
Ring robot i, on RING [k, j, m] (Algorithm 2)
    j == i: the message came back, reply [1, m] to k; m == 1: pass it to the ring neighbour
    behind; gap ahead > u_d (1 + margin): turn it back with m = 1 (to the robot behind); else pass
    it on with m = 0 to the robot ahead. With protocol 'short' a message with m = 1 goes straight
    to j when j is in the neighbour slots within `request_range` (fewer hops than the paper's
    return path; the paper preset keeps the hop-by-hop return). A robot drops a (k, j, 0) message
    it has already passed on (the ring changed and the message would circle forever).
Reservations
    a robot that grants a place ([1, 1] in Algorithm 1, m = 1 in Algorithm 2) counts u_d against
    its gaps until the newcomer is its ring neighbour, its gap has shrunk by u_d / 2, or
    `reserve_timeout`, so concurrent requests do not over-admit (not always: the gap test is
    local, `docs/admission.md` measures it).

Protocol 'safe' (not the env's default; the requester side is the same): a counting token with
locks that grants only on an exact count. N = the curve's capacity (robots know their task: its
length and u_d), h = `hop_timeout`, T = (N + 2) h a loop's lock time, T1 = (2 N - 1) h a leg's.
Locks
    a robot is locked while its own pass runs, and after it started or passed a token for that
    pass's lock time (T for a loop, T1 for a leg), and for max(T, T1) after it was first
    admitted (a newcomer).
Admitted robot j, on REQUEST from k
    not on the curve -> [0, 0]; locked -> [0, 1] ("busy": k asks again after (N + 3) h times
    one of BACKOFF_FACTORS hashed from k and the step (`backoff_slot`), so requesters answered
    together wait differently, with no `claim_retry` after a busy answer; after `BUSY_GIVE_UP`
    busy answers it tries the next curve as if refused, and once no curve is left that has
    neither refused it nor been given up, the curves it gave up in turn), except while j's own
    pass runs: then k is queued and
    answered from that pass's count; a ring of two (the same robot ahead and behind) of which j
    has the higher uid -> busy (with copies, repeats > 1, only if the other is out of reach:
    else a loop through it); alone on the curve -> n = 1; the ring of two, its robot out of
    reach -> n = 2. Otherwise, by which of its ring neighbours are within radio range (its arc
    gap is at most the radius, or it is in the neighbour slots within it):
    both: a loop, RING [k, 0, 0, 0] to the robot ahead (uid_j counts the robots the token
    reached) -- unless within CHAIN_MEMORY it saw that its ring is not a loop (it passed a
    leg's token, whose origin has a gap out of reach): then busy at once, no pass and no lock,
    so it does not lock the robots an end robot's leg needs; one: a leg away from the gap out
    of reach, RING [k, X, 0, 1] to the neighbour in reach, X = the neighbour across the gap
    (the robot the leg looks for); none: busy.
Ring robot i, on RING [k, c, 0, 0] from its robot behind (a loop)
    locked: drop it (another pass runs, or the token came round twice); else, if the robot
    ahead is within range, lock and pass RING [k, c + 1, 0, 0] to it, else drop it without
    locking (no loop: the pass cannot grant, so it needs no lock here).
Ring robot i, on RING [k, X, 0, 1] from a ring neighbour (a leg out)
    locked, or the sender is neither neighbour: drop it; else lock and pass it on to the
    neighbour on the other side if that one is within range and i is not X; else i ends the
    leg and sends it back, RING [k, 1, 1, i == X].
Ring robot i, on RING [k, c, 1, f] (a leg back)
    passes RING [k, c + 1, 1, f] to the robot it got the leg's token from.
Two gaps out of reach (for gap closing, `Preset.chase_speed`; it changes no rule above)
    a leg that ends with f = 0 proves the ring has a second gap out of reach besides its
    origin's, and a robot with neither ring neighbour in reach is between two: that robot, and
    with f = 0 the leg's end and every robot its token passes on the way back, note the time
    (`chase_at`); for CHASE_WINDOW after it the motion law closes its gaps
    (`baselines.controller.gap_closing`).
Copies
    every ring message and every reply goes `Preset.repeats` = r times on consecutive steps
    (a refusal max(2, r) times): a hop or an answer is lost only if every copy is, and the bus
    drops a copy after a delivered one as malformed, so nothing counts twice.
    r = 1 on a radio without loss; h covers the copies' r - 1 extra steps.
Requester (safe)
    asks only a ring robot beside its own entry point: within ENTRY_OFFSET of the curve near
    its closest point (the tangent line bent by the curvature there) and within `request_range`
    along it, so it enters the
    curve next to the robot that counts it, never across a bend or a waist (two gaps out of
    reach could not be counted again); with nobody to ask it slides along the standoff against
    the ring's direction at `Preset.slide_speed` (mode SLIDE), so it meets a chain's end robots,
    the ones whose legs count it, sooner.
j, when its token comes back with c
    a loop from behind: the ring holds n = c + 1 robots, exactly; a leg with f = 1: the leg
    went from j round the ring to the robot across j's gap, so n = c + 1 exactly (the ring
    keeps its order); f = 0: n >= c + 1. n < N (exact) grants k and the queued requesters while
    the curve stays at most N and the grants arrive within the lock (T or T1) of the pass's
    start (one per step, first in the outbox); n >= N (exact, or a lower bound) refuses k
    (the queued: busy), twice in a row (a lost refusal would waste the count; the bus drops
    the copy after a delivered one as malformed); no exact count, or nothing back within the
    lock: busy. Anything but a grant unlocks j. Granting passes are then serial -- each starts after every grant of the one
    before has arrived, so it counts the newcomers -- if the ring keeps its order during a pass
    and a hop takes at most h (`docs/admission.md` has the argument).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from baselines.presets import Preset, hop_timeout
from curve_env.spaces import Message, MsgType

BUSY_GIVE_UP = 5
"""protocol 'safe': after this many busy answers a requester treats the curve as refused by
itself (not by the curve: no refused flag) and tries the next one; when no curve is left that
has not refused it, it asks the first one it gave up again; `retry_after` clears it"""
ENTRY_OFFSET = 0.1
"""protocol 'safe': a requester asks only a ring robot within this distance of the curve near
its own closest point (the tangent line there bent by the curvature; within `request_range`
along it), so
it enters the curve next to the robot it asked, never across a bend or a waist [m]"""
BACKOFF_FACTORS = (1.0, 1.25, 1.5, 1.75, 2.0)
"""protocol 'safe': a requester answered busy waits (N + 3) h times one of these before it asks
again, picked by `backoff_slot` from its uid and the step of the answer: requesters whose
passes collided, and so were answered at the same step, pick different waits (a wait fixed
per robot, 1 + uid mod 3, kept three robots of equal uid mod 3 colliding for good)"""
HASH_MULTIPLIER = 0x45D9F3B
"""protocol 'safe': the multiplier of `backoff_slot`'s 32-bit integer hash"""
HASH_MASK = 0xFFFFFFFF
"""protocol 'safe': `backoff_slot` works on 32-bit integers"""
HASH_SHIFT = 16
"""protocol 'safe': `backoff_slot` folds the high half of its 32 bits into the low half"""
HASH_UID_STRIDE = 65599
"""protocol 'safe': `backoff_slot` hashes uid * HASH_UID_STRIDE + step (no two (uid, step)
pairs of an episode shorter than this many steps share a key)"""
CHAIN_MEMORY = 5.0
"""protocol 'safe': how long a robot that saw its ring is not a loop (it passed a leg's token,
whose origin has a gap out of reach) answers a request with both ring neighbours in reach busy
at once instead of starting a loop that would not close and lock the robots a leg needs [s]"""
TRACK, APPROACH, HOLD, CLEAR, STOP, SLIDE = "track", "approach", "hold", "clear", "stop", "slide"
"""motion modes: follow the curve (admitted); go onto the curve (to claim it); wait at the
standoff; move away from every curve; stand still; (protocol 'safe') move along the standoff
against the ring's direction at `Preset.slide_speed`"""


def in_reach(gap: float, uid: int, neighbours: NDArray, comm_radius: float) -> bool:
    """Whether the ring neighbour `uid` at arc gap `gap` [m] is within the radio's range
    `comm_radius` [m]: its arc gap is (the chord is no longer), or it is in the robot's
    neighbour slots (K, 8) within range."""
    if gap <= comm_radius:
        return True
    for row, d in zip(neighbours.tolist(),
                      np.hypot(neighbours[:, 1], neighbours[:, 2]).tolist()):
        if row[0] > 0.5 and round(row[5]) == uid and d <= comm_radius:
            return True
    return False


def backoff_slot(uid: int, step: int) -> int:
    """Index into BACKOFF_FACTORS for requester `uid` answered busy at control step `step`: a
    32-bit integer hash of the two (the same in `baselines.fastpath`), so robots answered at
    the same step spread their next requests."""
    x = (uid * HASH_UID_STRIDE + step) & HASH_MASK
    x = ((x ^ (x >> HASH_SHIFT)) * HASH_MULTIPLIER) & HASH_MASK
    x = ((x ^ (x >> HASH_SHIFT)) * HASH_MULTIPLIER) & HASH_MASK
    return (x ^ (x >> HASH_SHIFT)) % len(BACKOFF_FACTORS)


@dataclass(frozen=True)
class View:
    """The part of one robot's observation the protocol reads."""

    uid: int
    admitted: bool
    assigned: int  # curve index, -1 none
    obs_target: int  # the curve the observation's curve fields describe
    distance: float  # signed distance to obs_target [m]
    spacing: float  # u_d of obs_target [m]
    ring_gap: NDArray  # (2,) ahead, behind [m]
    ring_uid: NDArray  # (2,) ahead, behind, -1 none
    neighbours: NDArray  # (K, 8) NEIGHBOUR_FIELDS
    curves: NDArray  # (C, 5) CURVE_FIELDS
    inbox: NDArray  # (B, 7) INBOX_FIELDS
    curve_point: NDArray = None  # (2,) closest point of obs_target, robot frame [m]
    tangent: NDArray = None  # (2,) unit tangent there, robot frame
    curvature: float = 0.0  # signed curvature there [1/m]


@dataclass(frozen=True)
class Decision:
    """What one robot does this step."""

    target: int
    message: Message
    mode: str


@dataclass
class _Reservation:
    uid_k: int
    gap0: float  # the reserved gap when granted [m]: the gap ahead, or the smaller one
    ahead: bool  # True: granted on the gap ahead (Algorithm 2), else on both gaps (Algorithm 1)
    until: float  # [s]


@dataclass
class RobotProtocol:
    """One robot's admission memory and rules (see the module docstring)."""

    preset: Preset
    n_curves: int
    claim_tolerance: float
    control_dt: float
    outbox: deque = field(default_factory=deque)
    refused: dict = field(default_factory=dict)  # curve -> time refused [s]
    waiting_since: float | None = None  # time of the pending request [s]
    waiting_for: int = -1  # uid of j
    waiting_curve: int = -1  # the curve asked for
    retry_at: float | None = None  # all refused: when to try again [s]
    last_claim: float = -1e9
    last_reply: float = -1e9  # time of the last reply received, but for busy (safe) [s]
    busy_until: float = -1e9  # safe: no request before this [s] (j answered busy)
    busy_count: int = 0  # safe: busy answers since the last give-up
    originated: dict = field(default_factory=dict)  # uid_k -> time this robot started a ring pass
    passed: dict = field(default_factory=dict)  # (uid_k, uid_j) -> time passed on with m = 0
    reservations: list = field(default_factory=list)
    off_curve: dict = field(default_factory=dict)  # uid -> time it replied [0, 0] (not on the curve)
    capacities: tuple = ()  # N of each curve (protocol 'safe')
    lock_k: int = -1  # safe: the attempt this robot is locked for
    lock_at: float = -1e9  # safe: when it locked [s]
    lock_len: float = 0.0  # safe: how long that lock holds [s] (a loop's T, a leg's T1, a newcomer's)
    leg_from: int = -1  # safe: the robot this one got a one-leg token from (its way back)
    origin_at: float | None = None  # safe: when it started the pass of lock_k [s], None: not its pass
    comm_radius: float = 0.5  # the radio's range [m] (protocol 'safe')
    gave_up: set = field(default_factory=set)  # safe: curves left after BUSY_GIVE_UP busy answers
    queued: list = field(default_factory=list)  # safe: requesters j holds for its running pass
    now: float = 0.0  # the time of the current step [s]
    was_admitted: bool = False  # admitted at the last step
    chain_at: float = -1e9  # safe: when this robot last saw that its ring is not a loop [s]
    chase_at: float = -1e9  # safe: when it last learned its ring has two gaps out of reach [s]

    def __post_init__(self) -> None:
        # h None: a radio without delay (`ReferencePolicy` resolves it for its env's radio)
        self.preset = hop_timeout(self.preset, self.control_dt, 0)

    @property
    def protocol(self) -> str:
        """The rules this robot runs: the preset's protocol, 'safe' if it follows the env's."""
        return self.preset.protocol or "safe"

    # ------------------------------------------------------------------ helpers
    def _free(self, gap: float, u_d: float) -> bool:
        reserved = u_d * len(self.reservations)
        return gap - reserved > u_d * (1.0 + self.preset.gap_margin)

    def _send(self, msg: Message, copies: int = 1) -> None:
        for _ in range(copies):
            self.outbox.append(msg)

    def _send_count(self, msg: Message) -> None:
        """Queue a ring message or a reply `Preset.repeats` times (protocol 'safe'): the copies
        leave on consecutive steps, and the bus delivers one only if every copy before it was
        lost."""
        self._send(msg, self.preset.repeats)

    def target_curve(self) -> int:
        """First curve in preference order that has not refused this robot; if every curve
        refused it or was given up on (protocol 'safe', `BUSY_GIVE_UP`), the first given up on
        (ask again rather than wait `retry_after`); -1 if every curve refused it."""
        for c in range(self.n_curves):
            if c not in self.refused:
                return c
        for c in range(self.n_curves):
            if c in self.gave_up:
                return c
        return -1

    def _admitted_near(self, v: View, curve: int, radius: float, skip=(), entry: bool = False) -> int:
        """uid of the nearest admitted robot of `curve` in the neighbour slots within radius,
        other than those in `skip`; `entry`: only one beside this robot's entry point (within
        ENTRY_OFFSET of the curve near its closest point -- the tangent line bent by the
        curvature there, s^2 |kappa| / 2 at s along it -- and within `radius` along it)."""
        nb = v.neighbours
        nearest, nearest_d = -1, np.inf  # the first of equally near ones
        px, py = (float(x) for x in v.curve_point) if entry else (0.0, 0.0)
        tx, ty = (float(x) for x in v.tangent) if entry else (1.0, 0.0)
        bend = 0.5 * abs(float(v.curvature)) if entry else 0.0
        # a loop over the K slots: numpy calls on (K,) arrays cost more than this per step
        for row, d in zip(nb.tolist(), np.hypot(nb[:, 1], nb[:, 2]).tolist()):
            along = (row[1] - px) * tx + (row[2] - py) * ty
            across = abs((row[1] - px) * ty - (row[2] - py) * tx)
            if entry and (across > ENTRY_OFFSET + bend * along * along or abs(along) > radius):
                continue
            if row[0] > 0.5 and row[7] > 0.5 and round(row[6]) == curve and d <= radius:
                uid = round(row[5])
                if uid not in skip and (nearest < 0 or d < nearest_d):
                    nearest, nearest_d = uid, d
        return nearest

    # ------------------------------------------------------------------ step
    def step(self, v: View, now: float) -> Decision:
        """Read the inbox, update the memory, and decide this step's target, message and mode."""
        self.now = now
        if v.admitted and not self.was_admitted and self.protocol == "safe":
            # a newcomer takes part in no pass until every grant of the pass that admitted it
            self.lock_k, self.lock_at, self.lock_len = -1, now, self._newcomer_lock(v)
        self.was_admitted = v.admitted
        for row in v.inbox.tolist():
            if row[0] < 0.5:
                continue
            kind = MsgType(round(row[1]))
            sender, k, j = (round(x) for x in row[2:5])
            b0, b1 = bool(row[5] > 0.5), bool(row[6] > 0.5)
            safe = self.protocol == "safe"
            if kind == MsgType.REQUEST:
                (self._safe_request if safe else self._on_request)(v, now, k)
            elif kind == MsgType.RING:
                if safe:
                    if b0:
                        self._leg_back(v, k, j, b1)
                    elif b1:
                        self._leg_out(v, now, sender, k, j)
                    else:
                        self._safe_ring(v, now, sender, k, j)
                else:
                    self._on_ring(v, now, k, j, b0)
            elif kind == MsgType.REPLY:
                self._on_reply(v, now, sender, b0, b1)
        self._expire(v, now)
        if v.admitted:
            self.refused.clear()
            self.gave_up.clear()
            self.waiting_since, self.retry_at = None, None
            return Decision(v.assigned, self._pop(), TRACK)
        return self._seek(v, now)

    def _pop(self) -> Message:
        return self.outbox.popleft() if self.outbox else Message()

    def _reply_wait(self) -> float:
        """How long a requester waits for its reply [s]: `reply_timeout`; protocol 'safe' at most
        max(N + 2, 2 N - 1) h + 3 h for the curve asked (its request, j's longest wait for its
        token, a loop's (N + 2) h or a leg's (2 N - 1) h, the reply, and one h more): a lost
        message costs that, not `reply_timeout`."""
        if self.protocol != "safe" or self.waiting_curve < 0:
            return self.preset.reply_timeout
        n_cap = int(self.capacities[self.waiting_curve])
        return min(self.preset.reply_timeout, (max(n_cap + 2, 2 * n_cap - 1) + 3) * self.preset.hop_timeout)

    def _expire(self, v: View, now: float) -> None:
        ring = set(v.ring_uid.tolist())
        keep = []
        for r in self.reservations:
            gap = float(v.ring_gap[0]) if r.ahead else float(np.min(v.ring_gap))
            shrunk = gap < r.gap0 - 0.5 * v.spacing
            if now < r.until and r.uid_k not in ring and not shrunk and v.admitted:
                keep.append(r)
        self.reservations = keep
        horizon = self.preset.reply_timeout
        self.originated = {k: t for k, t in self.originated.items() if now - t < horizon}
        self.passed = {key: t for key, t in self.passed.items() if now - t < horizon}
        if self.waiting_since is not None and now - self.waiting_since > self._reply_wait():
            self.waiting_since, self.waiting_for, self.waiting_curve = None, -1, -1
        if self.origin_at is not None and now - self.origin_at > self.lock_len:
            self._answer(v, self.lock_k, -1)  # the token did not come back: busy

    # ------------------------------------------------------------------ admitted robots
    def _reserve(self, now: float, k: int, gap: float, ahead: bool) -> None:
        self.reservations.append(_Reservation(k, gap, ahead, now + self.preset.reserve_timeout))

    def _on_request(self, v: View, now: float, k: int) -> None:
        """Algorithm 1."""
        me = v.uid
        if not v.admitted or abs(v.distance) > self.claim_tolerance:
            self._send(Message(MsgType.REPLY, to=k, uid_k=k, uid_j=me, b0=False, b1=False))
            return
        gap_a, gap_b = float(v.ring_gap[0]), float(v.ring_gap[1])
        free_a, free_b = self._free(gap_a, v.spacing), self._free(gap_b, v.spacing)
        if (free_a and free_b) or (self.preset.protocol == "short" and (free_a or free_b)):
            self._reserve(now, k, min(gap_a, gap_b), ahead=False)
            self._send(Message(MsgType.REPLY, to=k, uid_k=k, uid_j=me, b0=True, b1=True))
            return
        ahead = int(v.ring_uid[0])
        if ahead < 0 or ahead == me:
            self._send(Message(MsgType.REPLY, to=k, uid_k=k, uid_j=me, b0=True, b1=False))
            return
        self.originated[k] = now
        self._send(Message(MsgType.RING, to=ahead, uid_k=k, uid_j=me, b0=False))

    def _on_ring(self, v: View, now: float, k: int, j: int, m: bool) -> None:
        """Algorithm 2."""
        me = v.uid
        if not v.admitted:
            return
        if j == me:
            self.originated.pop(k, None)
            self._send(Message(MsgType.REPLY, to=k, uid_k=k, uid_j=me, b0=True, b1=m))
            return
        ahead, behind = int(v.ring_uid[0]), int(v.ring_uid[1])
        back = self._back_to(v, j, behind)
        if m:
            if back >= 0:
                self._send(Message(MsgType.RING, to=back, uid_k=k, uid_j=j, b0=True))
            return
        if (k, j) in self.passed:
            return
        if self._free(float(v.ring_gap[0]), v.spacing) and back >= 0:
            self._reserve(now, k, float(v.ring_gap[0]), ahead=True)
            self._send(Message(MsgType.RING, to=back, uid_k=k, uid_j=j, b0=True))
            return
        if ahead >= 0:
            self.passed[(k, j)] = now
            self._send(Message(MsgType.RING, to=ahead, uid_k=k, uid_j=j, b0=False))

    # ------------------------------------------------------------------ protocol 'safe'
    def _capacity(self, v: View) -> int:
        return int(self.capacities[v.assigned])

    def _lock_time(self, v: View) -> float:
        """How long a robot that starts or passes a loop's token stays locked, and how long j
        waits for it to come round [s]: T = (N + 2) h, a loop of at most N hops and its grants
        (`_grants_allowed`: a pass that grants ends, and its grants arrive, within T of its
        start)."""
        return (self._capacity(v) + 2) * self.preset.hop_timeout

    def _leg_time(self, v: View) -> float:
        """The same for a one-leg pass [s]: T1 = (2 N - 1) h, a leg out and back over at most N
        robots (2 (N - 1) hops) and the reply; a granting leg (n <= N - 1, 2 (N - 2) hops) leaves
        three hops for its grants."""
        return (2 * self._capacity(v) - 1) * self.preset.hop_timeout

    def _newcomer_lock(self, v: View) -> float:
        """How long a newcomer takes part in no pass [s]: the longer of T and T1, so every grant
        of the pass that admitted it, loop or leg, has arrived."""
        return max(self._lock_time(v), self._leg_time(v))

    def _locked(self, v: View, now: float) -> bool:
        """Whether this robot takes part in no other pass now: its own pass runs, or it started
        or passed one, or was admitted, within that lock's time (so a pass counts distinct
        robots, and counts every newcomer of the passes before it)."""
        return self.origin_at is not None or now - self.lock_at < self.lock_len

    def _reachable(self, v: View, uid: int) -> bool:
        """Whether ring neighbour `uid` is within radio range (`in_reach`)."""
        if uid < 0 or uid == v.uid:
            return False
        side = 0 if uid == int(v.ring_uid[0]) else 1
        return in_reach(float(v.ring_gap[side]), uid, v.neighbours, self.comm_radius)

    def _answer(self, v: View, k: int, n: int) -> None:
        """j's answer to k and to the requesters queued behind k, for the ring's n robots (n < 0:
        no count). n < N grants k and then queued requesters while the curve stays at most N
        and their grants arrive within j's lock (`_grants_allowed`); n >= N refuses k, twice in
        a row (the queued get busy: they asked after the count began); no count is busy. Grants
        and refusals go first in the outbox; anything but a grant unlocks j."""
        cap = self._capacity(v)
        places = cap - n if n >= 0 else 0
        refused = n >= cap
        answers = [k] + self.queued
        n_grants = min(len(answers), places, self._grants_allowed(v, n))
        granted = n_grants > 0
        rep = self.preset.repeats
        pos = 0  # where the next answer that goes first is put
        for i, uid in enumerate(answers):
            ok = i < n_grants
            no = refused and i == 0
            msg = Message(MsgType.REPLY, to=uid, uid_k=uid, uid_j=v.uid, b0=ok or no, b1=not no)
            # `repeats` times, a refusal at least twice (one lost costs no count; the bus drops
            # a copy that comes after a delivered one as malformed)
            copies = max(2, rep) if no else rep
            for _ in range(copies):
                if ok or i == 0:
                    self.outbox.insert(pos, msg)
                    pos += 1
                else:
                    self.outbox.append(msg)
        self.queued = []
        self.origin_at = None
        if not granted:
            self.lock_k, self.lock_at = -1, -1e9

    def _grants_allowed(self, v: View, n: int) -> int:
        """How many grants j may send now: the m-th leaves m - 1 steps after the first and
        arrives within h, and the last must arrive while j's lock, taken when the pass began,
        holds (T = (N + 2) h for a loop, T1 = (2 N - 1) h for a leg): the next pass then counts
        every newcomer."""
        if n < 0:
            return 0
        hop = self.preset.hop_timeout
        elapsed = self.now - self.lock_at
        return max(int((self.lock_len - elapsed) / hop + 1e-9), 0)

    def _safe_request(self, v: View, now: float, k: int) -> None:
        me = v.uid
        if not v.admitted or abs(v.distance) > self.claim_tolerance:
            self._send_count(Message(MsgType.REPLY, to=k, uid_k=k, uid_j=me))
            return
        if self._locked(v, now):
            if (self.origin_at is not None and k != self.lock_k and k not in self.queued
                    and len(self.queued) < self._capacity(v) - 1):
                self.queued.append(k)  # answered from the running pass's count
            else:
                self._send_count(Message(MsgType.REPLY, to=k, uid_k=k, uid_j=me, b1=True))
            return
        ahead = int(v.ring_uid[0])
        if (ahead >= 0 and ahead == int(v.ring_uid[1]) and me > ahead
                and not (self.preset.repeats > 1 and self._reachable(v, ahead))):
            # a ring of two: only the lower uid counts it without a pass (its robot out of
            # reach: n = 2), so its single grant is the only one; with copies the higher uid
            # counts it with a loop through the lower one
            self._send_count(Message(MsgType.REPLY, to=k, uid_k=k, uid_j=me, b1=True))
            return
        self.lock_k, self.lock_at, self.lock_len = k, now, self._lock_time(v)
        if ahead < 0 or ahead == me:
            self._answer(v, k, 1)
            return
        behind = int(v.ring_uid[1])
        reach_a = self._reachable(v, ahead)
        reach_b = reach_a if ahead == behind else self._reachable(v, behind)
        if reach_a and reach_b and now - self.chain_at < CHAIN_MEMORY:
            # a loop that would not close: another robot has a gap out of reach (a leg passed
            # here) or this robot's last loop did not come back; busy, no pass, no lock
            self.lock_k, self.lock_at = -1, -1e9
            self._send_count(Message(MsgType.REPLY, to=k, uid_k=k, uid_j=me, b1=True))
        elif reach_a and reach_b:
            self.origin_at = now
            self._send_count(Message(MsgType.RING, to=ahead, uid_k=k, uid_j=0))
        elif ahead == behind:  # a ring of two out of each other's reach: n = 2
            self._answer(v, k, 2)
        elif reach_a or reach_b:  # one leg, away from the gap out of reach, to find the robot
            # across it (`_leg_out`)
            self.origin_at, self.lock_len = now, self._leg_time(v)
            to, find = (ahead, behind) if reach_a else (behind, ahead)
            self._send_count(Message(MsgType.RING, to=to, uid_k=k, uid_j=find, b1=True))
        else:  # both gaps out of reach: no loop, no leg, no count
            self.chase_at = now  # (and so two gaps out of reach)
            self._answer(v, k, -1)

    def _safe_ring(self, v: View, now: float, sender: int, k: int, hops: int) -> None:
        if not v.admitted:
            return
        ahead, behind = int(v.ring_uid[0]), int(v.ring_uid[1])
        if self.origin_at is not None and k == self.lock_k:  # j: round the whole ring ahead
            self._answer(v, k, hops + 1 if sender == behind else -1)  # (else the ring changed)
            return
        if self._locked(v, now) or sender != behind or not self._reachable(v, ahead):
            return  # (the robot ahead out of reach: the loop cannot close, j's pass ends busy;
            # a pass that cannot grant needs no lock here)
        self.lock_k, self.lock_at, self.lock_len = k, now, self._lock_time(v)
        self._send_count(Message(MsgType.RING, to=ahead, uid_k=k, uid_j=hops + 1))

    def _leg_out(self, v: View, now: float, sender: int, k: int, find: int) -> None:
        """A one-leg token RING [k, find, 0, 1] from a ring neighbour: pass it on, away from the
        sender, or end the leg -- this robot is `find` (j's ring neighbour across j's gap out of
        reach: the leg has gone round the whole ring), or its next robot is out of reach -- and
        send it back, RING [k, 1, 1, this robot is `find`]."""
        if not v.admitted:
            return
        ahead, behind = int(v.ring_uid[0]), int(v.ring_uid[1])
        if self.origin_at is not None and k == self.lock_k:  # j: the ring changed
            self._answer(v, k, -1)
            return
        if self._locked(v, now) or sender not in (ahead, behind):
            return
        nxt = behind if sender == ahead else ahead
        self.lock_k, self.lock_at, self.lock_len = k, now, self._leg_time(v)
        self.chain_at = now  # a leg: its origin has a gap out of reach
        self.leg_from = sender
        me = v.uid
        if me != find and nxt != sender and self._reachable(v, nxt):
            self._send_count(Message(MsgType.RING, to=nxt, uid_k=k, uid_j=find, b1=True))
        else:
            self._send_count(Message(MsgType.RING, to=sender, uid_k=k, uid_j=1, b0=True,
                                     b1=me == find))
            self.leg_from = -1
            if me != find:  # a second gap out of reach, beside this robot
                self.chase_at = now

    def _leg_back(self, v: View, k: int, c: int, found: bool) -> None:
        """A one-leg token on its way back, RING [k, c, 1, found] (c robots from here to the
        leg's end): pass it on towards j with c + 1; j counts n = c + 1 robots, exactly if the
        leg ended at the robot it looked for (found), else at least."""
        if not v.admitted:
            return
        if self.origin_at is not None and k == self.lock_k:  # j
            if not found:  # the leg ended at a second gap out of reach
                self.chase_at = self.now
            n = c + 1
            self._answer(v, k, n if found or n >= self._capacity(v) else -1)
            return
        if self.lock_k != k or self.leg_from < 0:
            return
        if not found:
            self.chase_at = self.now
        self._send_count(Message(MsgType.RING, to=self.leg_from, uid_k=k, uid_j=c + 1, b0=True,
                                 b1=found))
        self.leg_from = -1

    def _back_to(self, v: View, j: int, behind: int) -> int:
        """Where a message with m = 1 goes: straight to j when j is in this robot's neighbour
        slots within `request_range` (protocol 'short'), else the ring neighbour behind."""
        if self.preset.protocol == "short":
            nb = v.neighbours
            for row, d in zip(nb.tolist(), np.hypot(nb[:, 1], nb[:, 2]).tolist()):
                if row[0] > 0.5 and round(row[5]) == j and d <= self.preset.request_range:
                    return j
        return behind

    # ------------------------------------------------------------------ requesters
    def _on_reply(self, v: View, now: float, sender: int, b0: bool, b1: bool) -> None:
        if self.waiting_for not in (-1, sender):
            return
        c = self.waiting_curve if self.waiting_curve >= 0 else self.target_curve()
        self.waiting_since, self.waiting_for, self.waiting_curve = None, -1, -1
        if not (b1 and not b0):  # safe, busy: the back-off alone says when to ask again
            self.last_reply = now
        if b0 and not b1 and c >= 0:
            self.refused[c] = now
            self.gave_up.discard(c)
        if b1 and not b0:  # safe: busy, ask again after a back-off that differs between robots
            n_cap = self.capacities[c] if c >= 0 else 0
            factor = BACKOFF_FACTORS[backoff_slot(v.uid, round(now / self.control_dt))]
            self.busy_until = now + (n_cap + 3) * self.preset.hop_timeout * factor
            self.busy_count += 1
            if self.busy_count >= BUSY_GIVE_UP and c >= 0:  # try the next curve meanwhile
                self.refused[c], self.busy_count = now, 0
                self.gave_up.add(c)
                if len(self.refused) >= self.n_curves:  # none left: the others given up, in turn
                    for g in self.gave_up - {c}:
                        del self.refused[g]
                    self.gave_up = {c}
        elif not b0:
            self.off_curve[sender] = now

    def _seek(self, v: View, now: float) -> Decision:
        if self.retry_at is not None and now >= self.retry_at:
            self.refused.clear()
            self.gave_up.clear()
            self.retry_at = None
        c = self.target_curve()
        if c < 0:
            if self.retry_at is None:
                self.retry_at = now + self.preset.retry_after
            clear = bool(np.all(np.abs(v.curves[: self.n_curves, 1]) >= self.preset.clear_distance))
            return Decision(-1, self._pop(), STOP if clear else CLEAR)
        if v.obs_target != c:  # the observation describes another curve until the env switches
            return Decision(c, self._pop(), HOLD)
        msg = self._pop()
        self.off_curve = {u: t for u, t in self.off_curve.items() if now - t < self.preset.reply_timeout}
        if self.waiting_since is not None:
            return Decision(c, msg, HOLD)
        j = self._admitted_near(v, c, self.preset.request_range, skip=self.off_curve,
                                entry=self.protocol == "safe")
        if (j >= 0 and msg.type == MsgType.NONE and now - self.last_reply >= self.preset.claim_retry
                and now >= self.busy_until):
            self.waiting_since, self.waiting_for, self.waiting_curve = now, j, c
            return Decision(c, Message(MsgType.REQUEST, to=j, uid_k=v.uid), HOLD)
        # safe: nobody to ask now, move against the ring to meet its robots (a chain's ends)
        idle = SLIDE if self.protocol == "safe" else HOLD
        if self._admitted_near(v, c, np.inf) >= 0:  # an admitted robot of c in sight
            return Decision(c, msg, idle)
        if self.protocol == "safe" and now - self.last_claim < self.preset.reply_timeout:
            return Decision(c, msg, idle)  # the claim found c taken: wait for a ring robot
        if (abs(v.distance) < 0.8 * self.claim_tolerance and msg.type == MsgType.NONE
                and now - self.last_claim >= self.preset.claim_retry):
            self.last_claim = now
            return Decision(c, Message(MsgType.CLAIM), APPROACH)
        return Decision(c, msg, APPROACH)
