"""Message passing for the admission protocol: a radio that may fail, exchanges the env vouches for.

Robots run the protocol (`baselines.admission`); this module carries their messages and keeps
the admission state (who is admitted where, who was refused), which changes only through valid
exchanges (`docs/admission.md` has the rules and the protocols they carry).

Radio
    A message leaves its sender if its recipient is alive, not the sender, and within the
    communication radius; it is then lost with probability `loss` (drawn from the env's seeded
    generator, so runs repeat) and otherwise arrives `delay` control steps later (0: in the
    recipient's next observation), if the recipient is still alive. CLAIM is not a radio message:
    it takes effect when sent.
Exchanges (checked on arrival; a message that breaks a rule is malformed: counted, not delivered,
and it changes nothing)
    The sender of a message is the robot whose action carried it: the bus writes it into the
    inbox, and a field that names the sender must name it.
    REQUEST (uid_k = sender, uid_j = -1, bits 0) from a robot not admitted opens its attempt,
    addressed to the recipient j; the attempt records j, j's curve and the robots on it then.
    A new request abandons the sender's open attempt.
    REPLY (uid_k = recipient k, uid_j = sender) counts only as the answer of j to k's open
    attempt; bits (1, x) need j admitted to the attempt's curve. (1, 1) admits k, (1, 0)
    refuses k for that curve, (0, 0) closes the attempt ("not on the curve"), (0, 1) too
    (protocol 'safe': "busy, ask again"; malformed under 'paper').
    RING (uid_k = k) belongs to k's open attempt and follows its chain: the sender
    is the robot the last ring message of the attempt went to (j for the first), sender and
    recipient are admitted to the attempt's curve. Protocol 'paper': uid_j = j, b0 = m
    (Algorithm 2), b1 = 0. Protocol 'safe', one attempt's ring messages all of one pass:
    a loop, b0 = b1 = 0, uid_j = the token's count (the robots it reached before this
    message, each message adds one); or one leg: out (b0 = 0, b1 = 1) with uid_j = the robot
    it looks for, named by j's first message (admitted to the curve, not j) and the same on
    every hop, each to a robot the leg has not reached; then back (b0 = 1) along the same
    robots in reverse, each message from the robot holding the token to the one before it on
    the way out, uid_j = the robots from its sender to the leg's end (1 from the end robot)
    and b1 = whether the end robot is the robot looked for (the bus checks it).
    CLAIM (all fields none) admits a robot not admitted that is within `claim_tolerance` of its
    target curve with no robot admitted to that curve within the communication radius; under
    'safe' the curve must also be empty (the first robot has nobody to ask; any later one
    finds a ring robot passing by and asks it).
Referee
    With `referee` on, the bus never lets a curve hold more than its capacity N: a (1, 1) reply
    or a claim beyond N becomes a refusal, counted in `Counters.referee_overrides`.
Memory
    Open attempts: at most one per robot. Closed attempts: the last `MAX_CLOSED` in
    `MessageBus.closed`; `Counters.outcomes` counts all of them by outcome.
Implementation
    The state is arrays (open attempts by robot, closed ones in a ring buffer, the messages in
    flight in a FIFO queue, the counters) and a step is three compiled calls of
    `curve_env.exchanges`, where the rules above live (one function each): the radio's checks,
    the sends (counts, claims, the queue) and the deliveries (each message checked and applied
    on arrival, oldest first, then written into the inbox). Message loss draws one number per
    message that reaches the loss check, in row order, from its arena's generator, between the
    first two calls. `open`, `closed` and `counters` read the arrays as `Attempt` and `Counters`
    records.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from curve_env import exchanges as ex
from curve_env.spaces import DecodedActions, MsgType

PROTOCOLS = ("safe", "paper")
"""the exchanges the bus vouches for: what a RING message's uid_j carries"""
MAX_CLOSED = 4096
"""closed attempts kept for `env.admission_attempts` (older ones only counted)"""
OUTCOMES = ("admitted", "refused", "not_on_curve", "busy", "abandoned", "left", "claimed")


@dataclass
class Attempt:
    """One admission attempt of robot k, opened by its request (or a claim)."""

    uid_k: int
    curve: int
    n_on_curve: int
    start_step: int
    messages: int = 1
    outcome: str = "open"
    uid_j: int = -1
    """the robot the request went to"""
    holder: int = -1
    """the robot the attempt's last ring message went to (j before the first)"""
    rings: int = 0
    """valid ring messages of the attempt"""
    count: int = 0
    """protocol 'safe': the robots the attempt's loop token has reached"""
    leg: list = field(default_factory=list)
    """protocol 'safe', a one-leg pass: the robots its token went to on its way out, j first"""
    leg_find: int = -1
    """the robot the leg looks for (j's ring neighbour across j's gap out of reach)"""
    leg_back: int = -1
    """the index in `leg` of the robot holding the token on its way back (-1: not back yet)"""
    end_step: int = -1


@dataclass(slots=True)
class CommsStep:
    """What one step of message passing produced."""

    inbox: NDArray[np.float32]  # (n, B, 7) per receiving row
    sent: NDArray[np.int64]  # (n,) messages each row sent (any non-none type)
    links: NDArray[np.int64]  # (m, 3) delivered messages: sender row, receiver row, type


@dataclass
class Counters:
    """Totals over an episode (the single env) or over every arena since `reset` (the batched
    env, whose `arena_counters` has each arena's current episode)."""

    sent: int = 0
    delivered: int = 0
    out_of_range: int = 0
    lost: int = 0
    """dropped by the radio (`message_loss`) or whose recipient left before arrival"""
    malformed: int = 0
    referee_overrides: int = 0
    inbox_overflow: int = 0
    by_type: dict[str, int] = field(default_factory=lambda: {t.name.lower(): 0 for t in MsgType})
    outcomes: dict[str, int] = field(default_factory=lambda: dict.fromkeys(OUTCOMES, 0))

    @property
    def referee_rejected(self) -> int:
        """The old name of `referee_overrides`."""
        return self.referee_overrides

    @classmethod
    def from_tally(cls, tally: NDArray[np.int64]) -> Counters:
        """The counters of one row of the bus's tally (`curve_env.exchanges`, (T,))."""
        t = tally.tolist()
        cnt = cls(*t[:ex.BY_TYPE0])
        for kind in MsgType:
            cnt.by_type[kind.name.lower()] = t[ex.BY_TYPE0 + int(kind)]
        for o, name in enumerate(OUTCOMES):
            cnt.outcomes[name] = t[ex.OUTCOMES0 + o]
        return cnt

    def flat(self) -> dict[str, int]:
        """{name: count} in `COUNTER_NAMES` order (by_type and outcomes spelled out)."""
        values = ([getattr(self, name) for name in COUNTER_NAMES[:ex.BY_TYPE0]]
                  + [self.by_type[t.name.lower()] for t in MsgType]
                  + [self.outcomes[o] for o in OUTCOMES])
        return dict(zip(COUNTER_NAMES, values))


COUNTER_NAMES = (("sent", "delivered", "out_of_range", "lost", "malformed", "referee_overrides",
                  "inbox_overflow") + tuple(f"by_type_{t.name.lower()}" for t in MsgType)
                 + tuple(f"outcome_{o}" for o in OUTCOMES))
"""the tally's columns as flat names (`Counters`' fields, by_type and outcomes spelled out)"""


class BusSettings:
    """What every bus is made with, validated once: the settings below, and `_start(n_slots)`,
    each bus's own state. `MessageBus` and the test oracle (`tests/bus_oracle.py`) share it."""

    def __init__(self, n_slots: int, capacities: NDArray[np.int64], comm_radius: float,
                 n_inbox: int, claim_tolerance: float, *, protocol: str = "safe",
                 referee: bool = True, loss: float = 0.0, delay: int = 0,
                 rng: np.random.Generator | list[np.random.Generator] | None = None,
                 rng_slots: int = 0) -> None:
        # rng_slots > 0: `rng` is a list (one generator per arena of rng_slots slots, read
        # when a message is sent, so its owner may replace an arena's generator in the list)
        # and slot s's messages draw from rng[s // rng_slots]
        if protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}, got {protocol!r}")
        if loss > 0.0 and rng is None:
            raise ValueError("rng: a message_loss > 0 needs the env's random generator")
        self.capacities = np.asarray(capacities, dtype=np.int64)  # (C,)
        self.comm_radius = float(comm_radius)
        self.n_inbox = int(n_inbox)
        self.claim_tolerance = float(claim_tolerance)
        self.protocol = protocol
        self.referee = bool(referee)
        self.loss = float(loss)
        self.delay = int(delay)
        self._rng = rng
        self._rng_slots = int(rng_slots)
        self._arena_size = self._rng_slots or int(n_slots)
        """rows of one arena (a leg is at most this long)"""
        self.assigned = np.full(n_slots, -1, dtype=np.int64)  # (S,) curve each slot is admitted to
        n_arenas = n_slots // max(self._arena_size, 1)
        self.refused = np.zeros((n_slots, self.capacities.size // max(n_arenas, 1)), dtype=bool)
        """(S, C) refused by each curve of the row's own arena (local curve index c: global
        curve b * C + c), so its size grows with the rows, not with rows x arenas"""
        self._start(int(n_slots), n_arenas)

    def _start(self, n_slots: int, n_arenas: int) -> None:
        """The bus's own state for `n_slots` rows of `n_arenas` arenas."""
        raise NotImplementedError

    def counts(self) -> NDArray[np.int64]:
        """(C,) robots admitted to each curve."""
        a = self.assigned[self.assigned >= 0]
        return np.bincount(a, minlength=self.capacities.size).astype(np.int64)


class MessageBus(BusSettings):
    """Carries messages between robots (uids = slot indices) and keeps admission state.

    The state lives in arrays (`curve_env.exchanges`, which also holds the rules, compiled);
    `open` and `closed` are `Attempt` views of them, built when read. Made with
    `BusSettings`' arguments."""

    def _start(self, n_slots: int, n_arenas: int) -> None:
        self._counts = np.zeros(self.capacities.size, dtype=np.int64)
        self._att, self._leg, self._hist, self._hist_leg, self._tally, self._book = ex.new_state(
            n_slots, max(self._arena_size, 1), MAX_CLOSED, n_arenas)
        self._restarted = np.zeros(ex.N_TALLY, dtype=np.int64)
        """the tally rows of arenas' episodes that ended (`restart`), summed"""
        self._flight = np.zeros((n_slots + 16, 8), dtype=np.int64)
        self._queue = np.zeros(2, dtype=np.int64)  # the flight rows [head, tail)
        self._idle: CommsStep | None = None  # `_idle_step`'s held arrays
        self._closed: deque[Attempt] = deque(maxlen=MAX_CLOSED)
        self._closed_seen = 0
        self._step = 0

    def _bus(self) -> tuple:
        """The state arrays the rules read and write (`curve_env.exchanges`)."""
        return (self.assigned, self.refused, self.capacities, self._counts, self._att,
                self._leg, self._hist, self._hist_leg, self._tally, self._book)

    # ------------------------------------------------------------------ attempts as records
    @property
    def open(self) -> dict[int, Attempt]:
        """Open attempts by robot, in the order they were opened (a view: built when read)."""
        ks = np.flatnonzero(self._att[:, ex.OUTCOME] == ex.OPEN)
        ks = ks[np.argsort(self._att[ks, ex.SEQ], kind="stable")]
        return {int(k): self._attempt(self._att[k], self._leg[k], "open") for k in ks}

    @property
    def closed(self) -> deque[Attempt]:
        """The last `MAX_CLOSED` closed attempts, oldest first (records added when read)."""
        total = int(self._book[ex.N_CLOSED])
        first = max(self._closed_seen, total - MAX_CLOSED)
        for i in range(first, total):
            row = i % MAX_CLOSED
            self._closed.append(self._attempt(self._hist[row], self._hist_leg[row],
                                              OUTCOMES[self._hist[row, ex.OUTCOME]]))
        self._closed_seen = total
        return self._closed

    @staticmethod
    def _attempt(a: NDArray[np.int64], leg: NDArray[np.int64], outcome: str) -> Attempt:
        return Attempt(uid_k=int(a[ex.K]), curve=int(a[ex.CURVE]), n_on_curve=int(a[ex.N_ON]),
                       start_step=int(a[ex.START]), messages=int(a[ex.MESSAGES]),
                       outcome=outcome, uid_j=int(a[ex.UID_J]), holder=int(a[ex.HOLDER]),
                       rings=int(a[ex.RINGS]), count=int(a[ex.COUNT]),
                       leg=leg[:a[ex.LEG_LEN]].tolist(), leg_find=int(a[ex.LEG_FIND]),
                       leg_back=int(a[ex.LEG_BACK]), end_step=int(a[ex.END]))

    @property
    def counters(self) -> Counters:
        """The totals since the bus was made, every arena's (a record built when read)."""
        return Counters.from_tally(self._tally.sum(axis=0) + self._restarted)

    def arena_counters(self) -> NDArray[np.int64]:
        """(A, T) each arena's counters since its episode began (columns `COUNTER_NAMES`; one
        arena of all rows unless the bus was made with `rng_slots`)."""
        return self._tally.copy()

    # ------------------------------------------------------------------ robots come and go
    def leave(self, slots: NDArray[np.int64]) -> None:
        """Robots leaving free their places; their open attempts end."""
        ex.leave(self._bus(), np.asarray(slots, dtype=np.int64).reshape(-1), self._step)

    def restart(self, arenas: NDArray[np.int64]) -> None:
        """Arenas start a new episode: their rows `forget`, their counters start from 0 (the
        totals in `counters` keep what they counted)."""
        arenas = np.asarray(arenas, dtype=np.int64).reshape(-1)
        self.forget((arenas[:, None] * self._arena_size + np.arange(self._arena_size)).reshape(-1))
        self._restarted += self._tally[arenas].sum(axis=0)
        self._tally[arenas] = 0

    def forget(self, slots: NDArray[np.int64]) -> None:
        """Slots start afresh (an arena's new episode): not admitted, never refused, no open
        attempt (dropped uncounted), no message in flight from or to them."""
        slots = np.asarray(slots, dtype=np.int64)
        self.assigned[slots] = -1
        self.refused[slots] = False
        self._att[slots, ex.OUTCOME] = ex.NO_ATTEMPT
        head, tail = self._queue
        if tail > head:
            q = self._flight[head:tail]
            keep = q[~(np.isin(q[:, ex.SENDER], slots) | np.isin(q[:, ex.TO], slots))]
            self._flight[:len(keep)] = keep
            self._queue[:] = (0, len(keep))

    # ------------------------------------------------------------------ a step
    def step(self, step: int, slots: NDArray[np.int64], positions: NDArray,
             dec: DecodedActions, target: NDArray[np.int64],
             target_distance: NDArray[np.float64]) -> CommsStep:
        """Send the messages of alive robots `slots` (n,) at `positions` (n, 2) [m] and deliver
        those due.

        `target` (n,) is each robot's target curve and `target_distance` (n,) its signed
        distance to it [m] (used to check claims).
        """
        slots = _ints(slots)
        n = slots.shape[0]
        kind = _ints(dec.msg_type)
        idle = self.idle(step, n, kind)
        if idle is not None:
            return idle
        self._step = step
        to = _ints(dec.to)
        positions = np.ascontiguousarray(positions)
        fate, row_of, sent = ex.radio(self.assigned.size, slots, positions, kind, to,
                                      self.comm_radius)
        lost = self._draw_losses(slots, fate)
        self._make_room(n)
        bus = self._bus()
        safe = self.protocol == "safe"
        ex.send(bus, step, slots, positions, kind, to, _ints(dec.uid_k), _ints(dec.uid_j),
                np.ascontiguousarray(dec.b0, dtype=bool), np.ascontiguousarray(dec.b1, dtype=bool),
                _ints(target), np.ascontiguousarray(target_distance, dtype=np.float64), fate, lost,
                self._flight, self._queue, self.delay, safe, self.referee, self.claim_tolerance,
                self.comm_radius)
        inbox = np.zeros((n, self.n_inbox, 7), dtype=np.float32)
        links = ex.deliver(bus, step, self._flight, self._queue, row_of, inbox, safe,
                           self.referee)
        return CommsStep(inbox=inbox, sent=sent, links=links)

    def idle(self, step: int, n: int, msg_type: NDArray[np.int64]) -> CommsStep | None:
        """`step`'s result for n alive robots whose actions' message types are `msg_type` (n,)
        if nothing is sent (every type NONE) and no message is in flight: then nothing is sent
        or delivered, and the step needs neither positions nor targets. None otherwise: then
        `step` sends and delivers."""
        # count_nonzero: a third of `.any()`'s time at n = 10
        if self._queue[1] == self._queue[0] and not np.count_nonzero(msg_type):
            self._step = step
            return self._idle_step(n)
        return None

    def _idle_step(self, n: int) -> CommsStep:
        """The step of n robots in which nothing is sent or delivered: empty inboxes, no
        messages sent, no links; held while n stays (nobody writes into them: they are read,
        and an empty inbox has no message to rewrite)."""
        idle = self._idle
        if idle is None or idle.sent.shape[0] != n:
            idle = self._idle = CommsStep(inbox=np.zeros((n, self.n_inbox, 7), dtype=np.float32),
                                          sent=np.zeros(n, dtype=np.int64),
                                          links=np.zeros((0, 3), dtype=np.int64))
        return idle

    def _draw_losses(self, slots: NDArray[np.int64], fate: NDArray[np.int64]) -> NDArray[np.bool_]:
        """(n,) whether each message on the air is lost: one draw per such message, in row
        order from its sender's generator (no draw without `loss`)."""
        lost = np.zeros(fate.shape[0], dtype=bool)
        if self.loss <= 0.0:
            return lost
        on_air = np.flatnonzero(fate == ex.ON_AIR)
        if not on_air.size:
            return lost
        if not self._rng_slots:
            lost[on_air] = self._rng.random(on_air.size) < self.loss
            return lost
        groups: dict[int, tuple[np.random.Generator, list[int]]] = {}  # its rows, in order
        for r, s in zip(on_air.tolist(), slots[on_air].tolist()):
            g = self._rng[s // self._rng_slots]
            groups.setdefault(id(g), (g, []))[1].append(r)
        for g, rs in groups.values():
            lost[rs] = g.random(len(rs)) < self.loss
        return lost

    def _make_room(self, n: int) -> None:
        """Room in the flight queue for n more messages."""
        head, tail = (int(v) for v in self._queue)
        if tail + n <= self._flight.shape[0]:
            return
        live = self._flight[head:tail].copy()
        if live.shape[0] + n > self._flight.shape[0]:
            self._flight = np.zeros((2 * (live.shape[0] + n), 8), dtype=np.int64)
        self._flight[:live.shape[0]] = live
        self._queue[:] = (0, live.shape[0])


def _ints(a: NDArray) -> NDArray[np.int64]:
    return np.ascontiguousarray(a, dtype=np.int64)


def uid_j_names_robot(kind: NDArray[np.int64], b0: NDArray[np.bool_], b1: NDArray[np.bool_],
                      protocol: str) -> NDArray[np.bool_]:
    """Whether the uid_j field of messages of type `kind` (n,) with bits `b0`, `b1` (n,) names a
    robot (REQUEST, REPLY; RING under 'paper', and under 'safe' a one-leg token on its way out,
    b0 = 0 and b1 = 1), rather than carrying a count (the other RINGs under 'safe')."""
    kind = np.asarray(kind)
    ring = kind == MsgType.RING
    if protocol == "safe":
        ring &= ~np.asarray(b0, dtype=bool) & np.asarray(b1, dtype=bool)
    return (kind == MsgType.REQUEST) | (kind == MsgType.REPLY) | ring
