"""The test oracle of the message bus: `curve_env.comms.MessageBus` as it was in Python.

`tests/test_bus_oracle.py` runs it beside the compiled bus on random and forged message streams
and checks that both give the same inboxes, links, counters, admission state and attempts. It
is not used by the env: the rules the env runs live once, in `curve_env.exchanges`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from curve_env.comms import MAX_CLOSED, Attempt, BusSettings, CommsStep, Counters
from curve_env.spaces import DecodedActions, MsgType


@dataclass
class _InFlight:
    due: int
    sender: int
    to: int
    kind: MsgType
    uid_k: int
    uid_j: int
    b0: bool
    b1: bool


class OracleBus(BusSettings):
    """The bus as it was written in Python before `curve_env.exchanges` (one message at a time,
    `Attempt` records in a dict and a deque): the test oracle of the compiled one."""

    def _start(self, n_slots: int, n_arenas: int) -> None:
        self._arenas = [Counters() for _ in range(n_arenas)]
        self._restarted: list[Counters] = []
        self.open: dict[int, Attempt] = {}
        self.closed: deque[Attempt] = deque(maxlen=MAX_CLOSED)
        self._flight: deque[_InFlight] = deque()
        self._step = 0

    def leave(self, slots: NDArray[np.int64]) -> None:
        """Robots leaving free their places; their open attempts end."""
        for s in np.asarray(slots, dtype=np.int64):
            self.assigned[s] = -1
            self._end(int(s), "left")

    @property
    def counters(self) -> Counters:
        """The totals of every arena since the bus was made."""
        return _sum(self._arenas + self._restarted)

    def arena_counters(self) -> NDArray[np.int64]:
        """(A, T) each arena's counters since its episode began (columns `COUNTER_NAMES`)."""
        return np.array([list(c.flat().values()) for c in self._arenas], dtype=np.int64)

    def _cnt(self, row: int) -> Counters:
        return self._arenas[row // self._arena_size]

    def restart(self, arenas: NDArray[np.int64]) -> None:
        """Arenas start a new episode: their rows forget, their counters start from 0."""
        for b in np.asarray(arenas, dtype=np.int64).reshape(-1).tolist():
            self.forget(np.arange(b * self._arena_size, (b + 1) * self._arena_size))
            self._restarted.append(self._arenas[b])
            self._arenas[b] = Counters()

    def forget(self, slots: NDArray[np.int64]) -> None:
        """Slots start afresh (an arena's new episode): not admitted, never refused, no open
        attempt (dropped uncounted), no message in flight from or to them."""
        gone = set(np.asarray(slots, dtype=np.int64).tolist())
        self.assigned[slots] = -1
        self.refused[slots] = False
        for s in gone & self.open.keys():
            del self.open[s]
        if self._flight:
            self._flight = deque(m for m in self._flight if m.sender not in gone and m.to not in gone)

    def idle(self, step: int, n: int, msg_type: NDArray[np.int64]) -> None:
        """Never idle ahead of `step` (None: the pipeline calls `step`, which handles every
        step, the idle ones included)."""

    def step(self, step: int, slots: NDArray[np.int64], positions: NDArray,
             dec: DecodedActions, target: NDArray[np.int64],
             target_distance: NDArray[np.float64]) -> CommsStep:
        """Send the messages of alive robots `slots` (n,) at `positions` (n, 2) [m] and deliver
        those due.

        `target` (n,) is each robot's target curve and `target_distance` (n,) its signed
        distance to it [m] (used to check claims).
        """
        self._step = step
        n = slots.shape[0]
        sent = (dec.msg_type != MsgType.NONE).astype(np.int64)
        row_of = {int(s): r for r, s in enumerate(slots)} if (sent.any() or self._flight) else {}
        for r in np.flatnonzero(sent):
            kind = MsgType(int(dec.msg_type[r]))
            me = int(slots[r])
            cnt = self._cnt(me)
            cnt.sent += 1
            cnt.by_type[kind.name.lower()] += 1
            k, j, to = int(dec.uid_k[r]), int(dec.uid_j[r]), int(dec.to[r])
            b0, b1 = bool(dec.b0[r]), bool(dec.b1[r])
            if kind == MsgType.CLAIM:
                if (to, k, j, b0, b1) != (-1, -1, -1, False, False):
                    cnt.malformed += 1
                    continue
                self._claim(step, r, me, positions, slots, int(target[r]), target_distance[r])
                continue
            rr = row_of.get(to)
            if rr is None or to == me:
                cnt.malformed += 1
                continue
            if np.hypot(*(positions[rr] - positions[r])) > self.comm_radius:
                cnt.out_of_range += 1
                continue
            rng = self._rng[me // self._rng_slots] if self._rng_slots else self._rng
            if self.loss > 0.0 and rng.random() < self.loss:
                cnt.lost += 1
                continue
            self._flight.append(_InFlight(step + self.delay, me, to, kind, k, j, b0, b1))
        inbox = np.zeros((n, self.n_inbox, 7), dtype=np.float32)
        filled = np.zeros(n, dtype=np.int64)
        links: list[tuple[int, int, int]] = []
        while self._flight and self._flight[0].due <= step:
            m = self._flight.popleft()
            cnt = self._cnt(m.sender)
            rr = row_of.get(m.to)
            if rr is None:  # the recipient left while the message was in flight
                cnt.lost += 1
                continue
            if not self._valid(m):
                cnt.malformed += 1
                continue
            if filled[rr] >= self.n_inbox:
                cnt.inbox_overflow += 1
                continue
            inbox[rr, filled[rr]] = (1.0, float(m.kind), m.sender, m.uid_k, m.uid_j,
                                     float(m.b0), float(m.b1))
            filled[rr] += 1
            cnt.delivered += 1
            sr = row_of.get(m.sender, -1)
            if sr >= 0:
                links.append((sr, rr, int(m.kind)))
        return CommsStep(inbox=inbox, sent=sent,
                         links=np.asarray(links, dtype=np.int64).reshape(-1, 3))

    # ------------------------------------------------------------------ exchanges
    def _valid(self, m: _InFlight) -> bool:
        """Check message `m` on arrival against the exchange rules and apply it (see the module
        docstring); False: malformed, nothing changed."""
        if m.kind == MsgType.REQUEST:
            return self._request(m)
        if m.kind == MsgType.REPLY:
            return self._reply(m)
        return self._ring(m)

    def _request(self, m: _InFlight) -> bool:
        if (m.uid_k, m.uid_j, m.b0, m.b1) != (m.sender, -1, False, False):
            return False
        if self.assigned[m.sender] >= 0:
            return False
        self._end(m.sender, "abandoned")
        c = int(self.assigned[m.to])
        n_on = int(self.counts()[c]) if c >= 0 else 0
        self.open[m.sender] = Attempt(m.sender, c, n_on, self._step, uid_j=m.to, holder=m.to)
        return True

    def _reply(self, m: _InFlight) -> bool:
        att = self.open.get(m.to)
        if att is None or att.uid_j != m.sender or m.uid_k != m.to or m.uid_j != m.sender:
            return False
        if m.b1 and not m.b0 and self.protocol != "safe":
            return False
        c = att.curve
        if m.b0 and (c < 0 or self.assigned[m.sender] != c):
            return False
        admit = m.b0 and m.b1
        if admit and self.referee and self.counts()[c] >= self.capacities[c]:
            self._cnt(m.to).referee_overrides += 1
            m.b1 = admit = False
        att.messages += 1
        if admit:
            self.assigned[m.to] = c
        elif m.b0:
            self.refused[m.to, c % self.refused.shape[1]] = True
        self._end(m.to, "admitted" if admit else ("refused" if m.b0 else
                                                   ("busy" if m.b1 else "not_on_curve")))
        return True

    def _ring(self, m: _InFlight) -> bool:
        att = self.open.get(m.uid_k)
        if att is None or att.curve < 0 or m.sender != att.holder:
            return False
        if self.assigned[m.sender] != att.curve or self.assigned[m.to] != att.curve:
            return False
        if self.protocol == "paper":
            if m.uid_j != att.uid_j or m.b1:
                return False
        elif not self._safe_ring(att, m):
            return False
        att.rings += 1
        att.messages += 1
        att.holder = m.to
        return True

    def _safe_ring(self, att: Attempt, m: _InFlight) -> bool:
        """Check a safe-protocol RING `m` of attempt `att` (its chain and curve checked) and
        advance the pass: a loop's next count, a leg's next robot out or back."""
        if not m.b0 and not m.b1:  # a loop
            if att.leg or m.uid_j != att.count:
                return False
            att.count += 1
            return True
        if att.count:  # a loop already runs in this attempt
            return False
        if not m.b0:  # a leg on its way out
            find = m.uid_j  # X, a row (the pipeline turns an arena's uids into rows)
            if not att.leg:
                if (find == m.sender or not 0 <= find < self.assigned.size
                        or self.assigned[find] != att.curve):
                    return False
                att.leg, att.leg_find = [m.sender], find
            if att.leg_back >= 0 or find != att.leg_find or m.to in att.leg:
                return False
            att.leg.append(m.to)
            return True
        if not att.leg:  # back, but never out
            return False
        at = len(att.leg) - 1 if att.leg_back < 0 else att.leg_back
        found = att.leg[-1] == att.leg_find
        if at < 1 or m.to != att.leg[at - 1] or m.uid_j != len(att.leg) - at or m.b1 != found:
            return False
        att.leg_back = at - 1
        return True

    def _end(self, k: int, outcome: str) -> None:
        """Close robot k's open attempt, if any, with `outcome`."""
        att = self.open.pop(k, None)
        if att is not None:
            self._record(att, outcome)

    def _record(self, att: Attempt, outcome: str) -> None:
        att.outcome = outcome
        att.end_step = self._step
        self.closed.append(att)
        self._cnt(att.uid_k).outcomes[outcome] += 1

    def _claim(self, step: int, r: int, me: int, positions: NDArray, slots: NDArray,
               c: int, distance: float) -> None:
        valid = (
            self.assigned[me] < 0
            and 0 <= c < self.capacities.size
            and abs(distance) <= self.claim_tolerance
        )
        counts = self.counts()
        if valid and self.protocol == "safe":  # nobody to ask: the curve must be empty
            valid = counts[c] == 0
        if valid:
            on_c = self.assigned[slots] == c
            d = np.hypot(*(positions[on_c] - positions[r]).T) if on_c.any() else np.zeros(0)
            valid = not np.any(d <= self.comm_radius)
        if not valid:
            self._cnt(me).malformed += 1
            return
        if self.referee and counts[c] >= self.capacities[c]:
            self._cnt(me).referee_overrides += 1
            return
        self._end(me, "abandoned")
        self.assigned[me] = c
        self._record(Attempt(me, c, int(counts[c]), step, 1), "claimed")


def _sum(counters: list[Counters]) -> Counters:
    rows = np.array([list(c.flat().values()) for c in counters], dtype=np.int64)
    return Counters.from_tally(rows.sum(axis=0))
