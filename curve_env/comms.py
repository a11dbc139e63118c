"""Message passing for the admission protocol: delivery within range, inboxes, counts, referee.

Robots run the protocol (paper, Algorithms 1 and 2); this module only carries their messages:
a message reaches its recipient if both are alive and within the communication radius, and
arrives in the recipient's next observation. It counts every message, attributes messages to
the admission attempt of robot k (the uid_k field), and acts as a referee: it never lets a curve
hold more than its capacity N and ignores (and counts) messages that break the protocol.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from curve_env.spaces import DecodedActions, MsgType


@dataclass
class Attempt:
    """One admission attempt of robot k, opened by its request."""

    uid_k: int
    curve: int
    n_on_curve: int
    start_step: int
    messages: int = 1
    outcome: str = "open"


@dataclass
class CommsStep:
    """What one step of message passing produced."""

    inbox: NDArray[np.float32]  # (n, B, 7) per receiving row
    sent: NDArray[np.int64]  # (n,) messages each row sent (any non-none type)
    links: NDArray[np.int64]  # (m, 3) delivered messages: sender row, receiver row, type


@dataclass
class Counters:
    """Totals over an episode."""

    sent: int = 0
    delivered: int = 0
    out_of_range: int = 0
    malformed: int = 0
    referee_rejected: int = 0
    inbox_overflow: int = 0
    by_type: dict[str, int] = field(default_factory=lambda: {t.name.lower(): 0 for t in MsgType})


class MessageBus:
    """Carries messages between robots (uids = slot indices) and keeps admission state."""

    def __init__(self, n_slots: int, capacities: NDArray[np.int64], comm_radius: float,
                 n_inbox: int, claim_tolerance: float) -> None:
        self.capacities = np.asarray(capacities, dtype=np.int64)  # (C,)
        self.comm_radius = float(comm_radius)
        self.n_inbox = int(n_inbox)
        self.claim_tolerance = float(claim_tolerance)
        self.assigned = np.full(n_slots, -1, dtype=np.int64)  # (S,) curve each slot is admitted to
        self.refused = np.zeros((n_slots, self.capacities.size), dtype=bool)  # (S, C)
        self.counters = Counters()
        self.open: dict[int, Attempt] = {}
        self.closed: list[Attempt] = []

    def counts(self) -> NDArray[np.int64]:
        """(C,) robots admitted to each curve."""
        a = self.assigned[self.assigned >= 0]
        return np.bincount(a, minlength=self.capacities.size).astype(np.int64)

    def leave(self, slots: NDArray[np.int64]) -> None:
        """Robots leaving free their places; their open attempts end."""
        for s in np.asarray(slots, dtype=np.int64):
            self.assigned[s] = -1
            att = self.open.pop(int(s), None)
            if att is not None:
                att.outcome = "left"
                self.closed.append(att)

    def step(self, step: int, slots: NDArray[np.int64], positions: NDArray,
             dec: DecodedActions, target: NDArray[np.int64],
             target_distance: NDArray[np.float64]) -> CommsStep:
        """Process the messages of alive robots `slots` (n,) at `positions` (n, 2) [m].

        `target` (n,) is each robot's target curve and `target_distance` (n,) its signed
        distance to it [m] (used to check claims).
        """
        n = slots.shape[0]
        row_of = None
        inbox = np.zeros((n, self.n_inbox, 7), dtype=np.float32)
        filled = np.zeros(n, dtype=np.int64)
        sent = (dec.msg_type != MsgType.NONE).astype(np.int64)
        links: list[tuple[int, int, int]] = []
        cnt = self.counters
        for r in np.flatnonzero(sent):
            kind = MsgType(int(dec.msg_type[r]))
            me = int(slots[r])
            cnt.sent += 1
            cnt.by_type[kind.name.lower()] += 1
            if kind == MsgType.CLAIM:
                self._claim(step, r, me, positions, slots, int(target[r]), target_distance[r])
                continue
            to = int(dec.to[r])
            if row_of is None:
                row_of = {int(s): r for r, s in enumerate(slots)}
            rr = row_of.get(to)
            if rr is None or to == me:
                cnt.malformed += 1
                continue
            if np.hypot(*(positions[rr] - positions[r])) > self.comm_radius:
                cnt.out_of_range += 1
                continue
            k, j = int(dec.uid_k[r]), int(dec.uid_j[r])
            b0, b1 = bool(dec.b0[r]), bool(dec.b1[r])
            ok, b1 = self._check(step, kind, me, to, k, j, b0, b1)
            if not ok:
                cnt.malformed += 1
                continue
            att = self.open.get(k)
            if att is not None and kind != MsgType.REQUEST:
                att.messages += 1
            if kind == MsgType.REPLY:
                self._close(to, me, b0, b1)
            if filled[rr] >= self.n_inbox:
                cnt.inbox_overflow += 1
                continue
            inbox[rr, filled[rr]] = (1.0, float(kind), me, k, j, float(b0), float(b1))
            filled[rr] += 1
            cnt.delivered += 1
            links.append((r, rr, int(kind)))
        return CommsStep(inbox=inbox, sent=sent,
                         links=np.asarray(links, dtype=np.int64).reshape(-1, 3))

    def _check(self, step: int, kind: MsgType, me: int, to: int, k: int, j: int,
               b0: bool, b1: bool) -> tuple[bool, bool]:
        """Protocol checks; returns (valid, b1 after the referee)."""
        n_slots = self.assigned.size
        if kind == MsgType.REQUEST:
            if k != me or self.assigned[me] >= 0:
                return False, b1
            prev = self.open.pop(me, None)
            if prev is not None:
                prev.outcome = "abandoned"
                self.closed.append(prev)
            c = int(self.assigned[to])
            self.open[me] = Attempt(me, c, int(self.counts()[c]) if c >= 0 else 0, step)
            return True, b1
        if not (0 <= k < n_slots and 0 <= j < n_slots):
            return False, b1
        if kind == MsgType.RING:
            c = self.assigned[me]
            return bool(c >= 0 and self.assigned[to] == c), b1
        # reply: from j to k; "on curve" replies need an admitted sender
        if k != to or (b0 and self.assigned[me] < 0) or (b1 and not b0):
            return False, b1
        c = int(self.assigned[me])
        if b1 and (self.assigned[to] >= 0 or self.counts()[c] >= self.capacities[c]):
            self.counters.referee_rejected += 1
            return True, False
        return True, b1

    def _close(self, k: int, j: int, b0: bool, b1: bool) -> None:
        c = int(self.assigned[j])
        if b0 and b1:
            self.assigned[k] = c
        elif b0:
            self.refused[k, c] = True
        att = self.open.pop(k, None)
        if att is not None:
            att.outcome = "admitted" if (b0 and b1) else ("refused" if b0 else "not_on_curve")
            self.closed.append(att)

    def _claim(self, step: int, r: int, me: int, positions: NDArray, slots: NDArray,
               c: int, distance: float) -> None:
        counts = self.counts()
        valid = (
            self.assigned[me] < 0
            and 0 <= c < self.capacities.size
            and abs(distance) <= self.claim_tolerance
            and counts[c] < self.capacities[c]
        )
        if valid:
            on_c = self.assigned[slots] == c
            d = np.hypot(*(positions[on_c] - positions[r]).T) if on_c.any() else np.zeros(0)
            valid = not np.any(d <= self.comm_radius)
        if not valid:
            self.counters.malformed += 1
            return
        self.assigned[me] = c
        self.closed.append(Attempt(me, c, int(counts[c]), step, 1, "claimed"))
