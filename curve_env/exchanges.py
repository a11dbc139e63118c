"""The message bus's compiled kernels: the radio and the exchange rules over arrays.

Description
-----------
`curve_env.comms.MessageBus` keeps its state in the arrays below and runs one step as three
calls: `radio` (which messages leave: recipient alive, not the sender, within range), the loss
draws (in Python, from the arenas' generators, for the messages `radio` put on the air), `send`
(counts, claims, the radio's verdicts, the queue) and `deliver` (the messages due, each checked
against the exchange rules on arrival and applied, then written into its recipient's inbox).
The rules are those of `docs/admission.md` and `curve_env.comms`' docstring, one function each:
`request`, `reply`, `ring` (the chain), `ring_paper`, `ring_loop`, `ring_leg_out`,
`ring_leg_back`, `claim`. A rule returns False for a malformed message and then has changed
nothing.

State (every array int64 unless said)
-------------------------------------
| array | shape | content |
|---|---|---|
| `assigned` | (S,) | curve each row is admitted to, -1 none |
| `refused` | (S, C) bool | refused by that curve of the row's arena (local index: c mod C) |
| `capacities` | (C,) | N of each curve |
| `counts` | (C,) | robots admitted to each curve (`send` recounts it from `assigned`) |
| `att` | (S, F) | row k: k's open attempt, columns `K` ... `SEQ` (`OUTCOME`: `NO_ATTEMPT`) |
| `leg` | (S, L) | row k: the robots k's one-leg pass went to on its way out (`LEG_LEN`) |
| `hist` | (H, F) | closed attempts, a ring buffer (the i-th at i mod H), with `OUTCOME` |
| `hist_leg` | (H, L) | their legs |
| `tally` | (A, T) | each arena's counters (`SENT` ... `OUTCOMES0 + o`); a row's arena is row // (S // A) |
| `book` | (2,) | attempts ever closed (`N_CLOSED`: the next `hist` row) and opened (`N_OPENED`) |
| `flight` | (Q, 8) | messages in flight (`DUE` ... `B1`), a FIFO: rows `queue[0]:queue[1]` |

Attempt records hold at most one open attempt per robot and a leg of at most one entry per
robot of the arena (L = the arena's slots).
"""

from __future__ import annotations

import numba
import numpy as np

from curve_env.spaces import MsgType

# ---------------------------------------------------------------------- the state tuple
(IN_ASSIGNED, IN_REFUSED, IN_CAPACITIES, IN_COUNTS, IN_ATT, IN_LEG, IN_HIST, IN_HIST_LEG,
 IN_TALLY, IN_BOOK) = range(10)
"""positions in the `bus` tuple the rules take (the arrays of the table above)"""

# ---------------------------------------------------------------------- message types
NONE, REQUEST, REPLY, RING, CLAIM = (int(t) for t in MsgType)
"""`curve_env.spaces.MsgType` values, as plain ints for the kernels"""
N_TYPES = len(MsgType)

# ---------------------------------------------------------------------- attempt columns
K, CURVE, N_ON, START, MESSAGES, OUTCOME, UID_J, HOLDER, RINGS, COUNT = range(10)
LEG_LEN, LEG_FIND, LEG_BACK, END, SEQ = range(10, 15)
N_FIELDS = 15
"""columns of `att` and `hist`: an `curve_env.comms.Attempt`'s fields, `LEG_LEN` the length of
its leg and `SEQ` the order in which open attempts were opened"""
NO_ATTEMPT, OPEN = -2, -1
"""`OUTCOME` of a row of `att` without an open attempt, and of an open one"""
ADMITTED, REFUSED, NOT_ON_CURVE, BUSY, ABANDONED, LEFT, CLAIMED = range(7)
"""`OUTCOME` of a closed attempt: the index in `curve_env.comms.OUTCOMES`"""

# ---------------------------------------------------------------------- tally entries
SENT, DELIVERED, OUT_OF_RANGE, LOST, MALFORMED, REFEREE_OVERRIDES, INBOX_OVERFLOW = range(7)
BY_TYPE0 = 7
"""`tally[a, BY_TYPE0 + t]`: messages of arena a sent of type t"""
OUTCOMES0 = BY_TYPE0 + N_TYPES
"""`tally[a, OUTCOMES0 + o]`: attempts of arena a's robots closed with outcome o"""
N_TALLY = OUTCOMES0 + 7
N_CLOSED, N_OPENED = 0, 1
"""`book` entries"""

# ---------------------------------------------------------------------- in-flight columns
DUE, SENDER, TO, KIND, UID_K, MSG_UID_J, B0, B1 = range(8)

# ---------------------------------------------------------------------- the radio's verdicts
SILENT, CLAIMED_NOW, NO_RECIPIENT, TOO_FAR, ON_AIR = range(5)
"""per row: nothing sent, a claim (no radio), recipient not alive or the sender itself, beyond
the communication radius, on the air (the loss draw decides)"""


def new_state(n_rows: int, leg_size: int, n_closed: int, n_arenas: int = 1) -> tuple:
    """Fresh (att, leg, hist, hist_leg, tally, book) for `n_rows` robots in `n_arenas` arenas
    of equal size, legs of `leg_size`, the last `n_closed` closed attempts."""
    att = np.zeros((n_rows, N_FIELDS), dtype=np.int64)
    att[:, OUTCOME] = NO_ATTEMPT
    return (att, np.zeros((n_rows, leg_size), dtype=np.int64),
            np.zeros((n_closed, N_FIELDS), dtype=np.int64),
            np.zeros((n_closed, leg_size), dtype=np.int64),
            np.zeros((n_arenas, N_TALLY), dtype=np.int64), np.zeros(2, dtype=np.int64))


@numba.njit(cache=True)
def _arena(bus, row):  # pragma: no cover
    """The arena of robot `row` (the tally's row it counts in)."""
    return row // (bus[IN_ATT].shape[0] // bus[IN_TALLY].shape[0])


# ---------------------------------------------------------------------- attempts
@numba.njit(cache=True)
def _record(bus, k, outcome, step):  # pragma: no cover
    """Append robot k's attempt to the closed ones with `outcome`."""
    hist, hist_leg, book = bus[IN_HIST], bus[IN_HIST_LEG], bus[IN_BOOK]
    i = book[N_CLOSED] % hist.shape[0]
    hist[i, :] = bus[IN_ATT][k]
    hist[i, OUTCOME] = outcome
    hist[i, END] = step
    hist_leg[i, :] = bus[IN_LEG][k]
    book[N_CLOSED] += 1
    bus[IN_TALLY][_arena(bus, k), OUTCOMES0 + outcome] += 1


@numba.njit(cache=True)
def end(bus, k, outcome, step):  # pragma: no cover
    """Close robot k's open attempt, if any, with `outcome`."""
    att = bus[IN_ATT]
    if 0 <= k < att.shape[0] and att[k, OUTCOME] == OPEN:
        _record(bus, k, outcome, step)
        att[k, OUTCOME] = NO_ATTEMPT


@numba.njit(cache=True)
def _assign(assigned, counts, k, c):  # pragma: no cover
    """Admit robot k to curve c (-1: none), keeping `counts`."""
    if assigned[k] >= 0:
        counts[assigned[k]] -= 1
    assigned[k] = c
    if c >= 0:
        counts[c] += 1


@numba.njit(cache=True)
def _open(bus, k, j, c, n_on, step):  # pragma: no cover
    """Open robot k's attempt addressed to j, for curve c holding n_on robots."""
    att, leg, book = bus[IN_ATT], bus[IN_LEG], bus[IN_BOOK]
    a = att[k]
    a[:] = 0
    a[K], a[CURVE], a[N_ON], a[START], a[MESSAGES], a[OUTCOME] = k, c, n_on, step, 1, OPEN
    a[UID_J], a[HOLDER], a[LEG_FIND], a[LEG_BACK], a[END] = j, j, -1, -1, -1
    a[SEQ] = book[N_OPENED]
    book[N_OPENED] += 1
    leg[k, :] = 0


# ---------------------------------------------------------------------- the exchange rules
@numba.njit(cache=True)
def request(bus, m, step):  # pragma: no cover
    """REQUEST (uid_k = sender, uid_j = -1, bits 0) from a robot not admitted opens its attempt,
    addressed to the recipient j, for j's curve and the robots on it now; a new request
    abandons the sender's open attempt."""
    assigned, counts = bus[IN_ASSIGNED], bus[IN_COUNTS]
    sender, to = m[SENDER], m[TO]
    if m[UID_K] != sender or m[MSG_UID_J] != -1 or m[B0] or m[B1]:
        return False
    if assigned[sender] >= 0:
        return False
    end(bus, sender, ABANDONED, step)
    c = assigned[to]
    _open(bus, sender, to, c, counts[c] if c >= 0 else 0, step)
    return True


@numba.njit(cache=True)
def reply(bus, m, step, safe, referee):  # pragma: no cover
    """REPLY (uid_k = recipient k, uid_j = sender) counts only as j's answer to k's open
    attempt; bits (1, x) need j admitted to the attempt's curve. (1, 1) admits k (a refusal if
    the referee finds the curve full: then b1 of `m` becomes 0), (1, 0) refuses k for the
    curve, (0, 0) closes the attempt, (0, 1) too under 'safe' (busy; malformed under 'paper')."""
    assigned, refused, capacities = bus[IN_ASSIGNED], bus[IN_REFUSED], bus[IN_CAPACITIES]
    counts, att, tally = bus[IN_COUNTS], bus[IN_ATT], bus[IN_TALLY]
    sender, to = m[SENDER], m[TO]
    a = att[to]
    if a[OUTCOME] != OPEN or a[UID_J] != sender or m[UID_K] != to or m[MSG_UID_J] != sender:
        return False
    b0, b1 = m[B0] != 0, m[B1] != 0
    if b1 and not b0 and not safe:
        return False
    c = a[CURVE]
    if b0 and (c < 0 or assigned[sender] != c):
        return False
    admit = b0 and b1
    if admit and referee and counts[c] >= capacities[c]:
        tally[_arena(bus, to), REFEREE_OVERRIDES] += 1
        m[B1] = 0
        admit = b1 = False
    a[MESSAGES] += 1
    if admit:
        _assign(assigned, counts, to, c)
    elif b0:  # the columns are the recipient's arena's curves: global c = b * C + local
        refused[to, c % refused.shape[1]] = True
    end(bus, to, ADMITTED if admit else (REFUSED if b0 else (BUSY if b1 else NOT_ON_CURVE)),
        step)
    return True


@numba.njit(cache=True)
def ring(bus, m, safe):  # pragma: no cover
    """RING (uid_k = k) belongs to k's open attempt and follows its chain: the sender holds the
    token (the robot the attempt's last ring message went to, j for the first), sender and
    recipient are admitted to the attempt's curve; then the protocol's pass rules."""
    assigned, att, leg = bus[IN_ASSIGNED], bus[IN_ATT], bus[IN_LEG]
    k, sender, to = m[UID_K], m[SENDER], m[TO]
    if not 0 <= k < att.shape[0]:
        return False
    a = att[k]
    if a[OUTCOME] != OPEN or a[CURVE] < 0 or sender != a[HOLDER]:
        return False
    if assigned[sender] != a[CURVE] or assigned[to] != a[CURVE]:
        return False
    if not safe:
        if not ring_paper(a, m):
            return False
    elif m[B0] == 0 and m[B1] == 0:
        if not ring_loop(a, m):
            return False
    elif a[COUNT] != 0:  # a loop already runs in this attempt
        return False
    elif m[B0] == 0:
        if not ring_leg_out(a, leg[k], assigned, m):
            return False
    elif not ring_leg_back(a, leg[k], m):
        return False
    a[RINGS] += 1
    a[MESSAGES] += 1
    a[HOLDER] = to
    return True


@numba.njit(cache=True)
def ring_paper(a, m):  # pragma: no cover
    """Protocol 'paper': uid_j = j, b0 = m (Algorithm 2), b1 = 0."""
    return m[MSG_UID_J] == a[UID_J] and m[B1] == 0


@numba.njit(cache=True)
def ring_loop(a, m):  # pragma: no cover
    """Protocol 'safe', a loop (b0 = b1 = 0): uid_j = the robots the token reached before this
    message; each message adds one. Not in an attempt whose pass is a leg."""
    if a[LEG_LEN] != 0 or m[MSG_UID_J] != a[COUNT]:
        return False
    a[COUNT] += 1
    return True


@numba.njit(cache=True)
def ring_leg_out(a, leg, assigned, m):  # pragma: no cover
    """Protocol 'safe', a leg on its way out (b0 = 0, b1 = 1): uid_j = X, the robot it looks
    for, named by j's first message (admitted to the curve, so of j's arena, and not j) and the
    same on every hop, each to a robot the leg has not reached."""
    sender, to = m[SENDER], m[TO]
    find = m[MSG_UID_J]
    n = a[LEG_LEN]
    if n == 0:
        if (find == sender or not 0 <= find < assigned.shape[0]
                or assigned[find] != a[CURVE]):
            return False
        leg[0] = sender
        a[LEG_LEN] = n = 1
        a[LEG_FIND] = find
    if a[LEG_BACK] >= 0 or find != a[LEG_FIND]:
        return False
    for i in range(n):
        if leg[i] == to:
            return False
    if n >= leg.shape[0]:
        raise ValueError("a leg longer than the arena: its robots are not distinct")
    leg[n] = to
    a[LEG_LEN] = n + 1
    return True


@numba.njit(cache=True)
def ring_leg_back(a, leg, m):  # pragma: no cover
    """Protocol 'safe', a leg on its way back (b0 = 1): from the robot holding the token to the
    one before it on the way out, uid_j = the robots from its sender to the leg's end (1 from
    the end robot), b1 = whether the end robot is the robot looked for."""
    n = a[LEG_LEN]
    if n == 0:  # back, but never out
        return False
    at = n - 1 if a[LEG_BACK] < 0 else a[LEG_BACK]
    found = leg[n - 1] == a[LEG_FIND]
    if at < 1 or m[TO] != leg[at - 1] or m[MSG_UID_J] != n - at or (m[B1] != 0) != found:
        return False
    a[LEG_BACK] = at - 1
    return True


@numba.njit(cache=True)
def claim(bus, step, r, me, positions, slots, c, distance, safe, referee, tolerance,
          radius):  # pragma: no cover
    """CLAIM (all fields none; checked by `send`) admits robot `me` (row r, at positions[r])
    not admitted, within `tolerance` [m] of its target curve c (signed `distance` [m]), with no
    robot admitted to c within `radius` [m]; under 'safe' c must be empty. The referee turns a
    claim beyond N into nothing but its count. False: malformed."""
    assigned, capacities = bus[IN_ASSIGNED], bus[IN_CAPACITIES]
    counts, tally = bus[IN_COUNTS], bus[IN_TALLY]
    valid = assigned[me] < 0 and 0 <= c < capacities.shape[0] and abs(distance) <= tolerance
    if valid and safe:  # nobody to ask: the curve must be empty
        valid = counts[c] == 0
    if valid:
        x, y = positions[r, 0], positions[r, 1]
        for i in range(slots.shape[0]):
            if (assigned[slots[i]] == c
                    and np.hypot(positions[i, 0] - x, positions[i, 1] - y) <= radius):
                valid = False
                break
    if not valid:
        return False
    if referee and counts[c] >= capacities[c]:
        tally[_arena(bus, me), REFEREE_OVERRIDES] += 1
        return True
    end(bus, me, ABANDONED, step)
    n_on = counts[c]
    _assign(assigned, counts, me, c)
    _open(bus, me, -1, c, n_on, step)
    end(bus, me, CLAIMED, step)
    return True


# ---------------------------------------------------------------------- the phases
@numba.njit(cache=True)
def radio(n_rows, slots, positions, kind, to, radius):  # pragma: no cover
    """Each row's verdict (`SILENT` ... `ON_AIR`), the rows of the alive robots by slot (-1:
    not alive; the last row of a slot listed twice) and the messages each row sent (0 or 1)."""
    n = slots.shape[0]
    row_of = np.full(n_rows, -1, dtype=np.int64)
    for r in range(n):
        row_of[slots[r]] = r
    fate = np.zeros(n, dtype=np.int64)
    sent = np.zeros(n, dtype=np.int64)
    for r in range(n):
        kd = kind[r]
        if kd < 0 or kd >= N_TYPES:
            raise ValueError("message type out of range")
        if kd == NONE:
            continue
        sent[r] = 1
        if kd == CLAIM:
            fate[r] = CLAIMED_NOW
            continue
        t = to[r]
        rr = row_of[t] if 0 <= t < n_rows else -1
        if rr < 0 or t == slots[r]:
            fate[r] = NO_RECIPIENT
        elif np.hypot(positions[rr, 0] - positions[r, 0],
                      positions[rr, 1] - positions[r, 1]) > radius:
            fate[r] = TOO_FAR
        else:
            fate[r] = ON_AIR
    return fate, row_of, sent


@numba.njit(cache=True)
def send(bus, step, slots, positions, kind, to, uid_k, uid_j, b0, b1, target, distance, fate,
         lost, flight, queue, delay, safe, referee, tolerance, radius):  # pragma: no cover
    """Count every row's message in row order, apply claims as they come, and queue the
    messages on the air that were not `lost` (due `delay` steps after `step`)."""
    assigned, counts, tally = bus[IN_ASSIGNED], bus[IN_COUNTS], bus[IN_TALLY]
    counts[:] = 0
    for s in range(assigned.shape[0]):
        if assigned[s] >= 0:
            counts[assigned[s]] += 1
    tail = queue[1]
    for r in range(slots.shape[0]):
        f = fate[r]
        if f == SILENT:
            continue
        kd = kind[r]
        t = tally[_arena(bus, slots[r])]
        t[SENT] += 1
        t[BY_TYPE0 + kd] += 1
        if f == CLAIMED_NOW:
            if (to[r] != -1 or uid_k[r] != -1 or uid_j[r] != -1 or b0[r] or b1[r]
                    or not claim(bus, step, r, slots[r], positions, slots, target[r],
                                 distance[r], safe, referee, tolerance, radius)):
                t[MALFORMED] += 1
        elif f == NO_RECIPIENT:
            t[MALFORMED] += 1
        elif f == TOO_FAR:
            t[OUT_OF_RANGE] += 1
        elif lost[r]:
            t[LOST] += 1
        else:
            q = flight[tail]
            q[DUE], q[SENDER], q[TO], q[KIND] = step + delay, slots[r], to[r], kd
            q[UID_K], q[MSG_UID_J], q[B0], q[B1] = uid_k[r], uid_j[r], b0[r], b1[r]
            tail += 1
    queue[1] = tail


@numba.njit(cache=True)
def deliver(bus, step, flight, queue, row_of, inbox, safe, referee):  # pragma: no cover
    """Deliver the messages due by `step`, oldest first: a recipient gone loses it, a message
    that breaks the rules is malformed, a full inbox overflows; the others go into `inbox`
    (n, B, 7). Returns the links (m, 3): sender row (if alive), receiver row, type."""
    tally = bus[IN_TALLY]
    head, tail = queue[0], queue[1]
    filled = np.zeros(inbox.shape[0], dtype=np.int64)
    links = np.empty((max(tail - head, 0), 3), dtype=np.int64)
    n_links = 0
    n_rows = row_of.shape[0]
    while head < tail and flight[head, DUE] <= step:
        m = flight[head]
        head += 1
        t = tally[_arena(bus, m[SENDER])]
        rr = row_of[m[TO]] if 0 <= m[TO] < n_rows else -1
        if rr < 0:  # the recipient left while the message was in flight
            t[LOST] += 1
            continue
        kd = m[KIND]
        if kd == REQUEST:
            valid = request(bus, m, step)
        elif kd == REPLY:
            valid = reply(bus, m, step, safe, referee)
        else:
            valid = ring(bus, m, safe)
        if not valid:
            t[MALFORMED] += 1
            continue
        if filled[rr] >= inbox.shape[1]:
            t[INBOX_OVERFLOW] += 1
            continue
        slot = inbox[rr, filled[rr]]
        slot[0], slot[1], slot[2] = 1.0, kd, m[SENDER]
        slot[3], slot[4], slot[5], slot[6] = m[UID_K], m[MSG_UID_J], m[B0], m[B1]
        filled[rr] += 1
        t[DELIVERED] += 1
        sr = row_of[m[SENDER]] if 0 <= m[SENDER] < n_rows else -1
        if sr >= 0:
            links[n_links, 0], links[n_links, 1], links[n_links, 2] = sr, rr, kd
            n_links += 1
    if head == tail:
        head = tail = 0
    queue[0], queue[1] = head, tail
    return links[:n_links]


@numba.njit(cache=True)
def leave(bus, slots, step):  # pragma: no cover
    """Robots `slots` leave, in order: not admitted, their open attempts end ("left")."""
    assigned = bus[IN_ASSIGNED]
    for s in slots:
        assigned[s] = -1
        end(bus, s, LEFT, step)
