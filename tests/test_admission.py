"""Admission you can trust: exchanges the message bus vouches for, forged messages that change
nothing, the safe protocol without the referee, and the radio's config keys.

Bus tests drive `curve_env.comms.MessageBus` directly with decoded actions, so every message is
exactly the one written; episode tests run `benchmarks.admission`'s scenario (two curves, joins
and leaves, simultaneous joiners) with the referee off.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from baselines import EPUCK
from baselines.admission import BACKOFF_FACTORS, BUSY_GIVE_UP, RobotProtocol, backoff_slot
from baselines.fastpath import _backoff_slot
from baselines.presets import get
from benchmarks.admission import Tally, episode
from curve_env.comms import MAX_CLOSED, MessageBus
from curve_env.env import CurveTrackingEnv
from curve_env.spaces import DecodedActions, MsgType
from tests.test_baselines import proto, view

R, K, J, I, A = 0, 1, 2, 3, 4
"""slots: R a requester, K another requester, J and I admitted to curve 0, A admitted to curve 1"""
POS = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [0.3, 0.0], [0.2, 0.1]])


def bus(protocol: str = "safe", referee: bool = False) -> MessageBus:
    b = MessageBus(5, np.array([3, 3]), comm_radius=0.5, n_inbox=8, claim_tolerance=0.05,
                   protocol=protocol, referee=referee)
    b.assigned[[J, I, A]] = [0, 0, 1]
    return b


def send(b: MessageBus, step: int, *msgs, pos: np.ndarray = POS):
    """One bus step in which each (sender, type, to, uid_k, uid_j, b0, b1) is sent by robots at
    `pos` (every robot's target is curve 0, at distance 0); returns the inbox (n, B, 7)."""
    n = pos.shape[0]
    z = np.zeros(n, dtype=np.int64)
    dec = DecodedActions(motion=np.zeros((n, 2)), target=z.copy(), msg_type=z.copy(),
                         to=z - 1, uid_k=z - 1, uid_j=z - 1, b0=np.zeros(n, bool),
                         b1=np.zeros(n, bool))
    for sender, kind, to, k, j, b0, b1 in msgs:
        dec.msg_type[sender], dec.to[sender] = int(kind), to
        dec.uid_k[sender], dec.uid_j[sender] = k, j
        dec.b0[sender], dec.b1[sender] = b0, b1
    return b.step(step, np.arange(n), pos, dec, z.copy(), np.zeros(n)).inbox


def state(b: MessageBus):
    """Everything admission changes: assignment, refusals, open attempts and their counts."""
    opened = {k: (a.uid_j, a.holder, a.rings, a.messages) for k, a in b.open.items()}
    return (b.assigned.tolist(), b.refused.tolist(), opened,
            [(a.uid_k, a.outcome, a.messages) for a in b.closed])


# ---------------------------------------------------------------------- the known exploits
@pytest.mark.parametrize("protocol", ["safe", "paper"])
def test_an_unsolicited_reply_with_a_forged_uid_j_admits_nobody(protocol):
    b = bus(protocol)
    send(b, 1, (J, MsgType.REPLY, R, R, I, True, True))  # J claims to be I
    send(b, 2, (J, MsgType.REPLY, R, R, J, True, True))  # J as itself, but R never asked
    assert b.assigned[R] == -1 and b.counters.malformed == 2 and not b.closed


@pytest.mark.parametrize("protocol", ["safe", "paper"])
def test_a_third_robot_cannot_refuse_an_open_attempt(protocol):
    b = bus(protocol)
    send(b, 1, (R, MsgType.REQUEST, J, R, -1, False, False))
    send(b, 2, (I, MsgType.REPLY, R, R, I, True, False))
    assert R in b.open and not b.refused[R].any() and b.counters.malformed == 1
    send(b, 3, (J, MsgType.REPLY, R, R, J, True, False))  # the asked robot may
    assert R not in b.open and b.refused[R, 0] and b.closed[-1].outcome == "refused"


@pytest.mark.parametrize("protocol", ["safe", "paper"])
def test_forged_rings_do_not_inflate_another_robots_attempt(protocol):
    b = bus(protocol)
    send(b, 1, (R, MsgType.REQUEST, J, R, -1, False, False))
    for step in range(2, 52):  # I was never handed the token; A is on another curve
        send(b, step, (I, MsgType.RING, J, R, J if protocol == "paper" else 0, False, False),
             (A, MsgType.RING, I, R, J, False, False))
    assert b.open[R].messages == 1 and b.open[R].rings == 0 and b.counters.malformed == 100
    send(b, 60, (J, MsgType.RING, I, R, J if protocol == "paper" else 0, False, False))
    assert b.open[R].messages == 2 and b.open[R].holder == I


@pytest.mark.parametrize("protocol", ["safe", "paper"])
def test_a_flooding_robot_keeps_attempt_memory_bounded(protocol):
    b = bus(protocol)
    for step in range(2000):
        for _ in range(3):  # 6,000 requests: each abandons the last
            send(b, step, (R, MsgType.REQUEST, J, R, -1, False, False))
    assert len(b.open) == 1 and len(b.closed) == MAX_CLOSED
    assert b.counters.outcomes["abandoned"] == 6000 - 1


# ---------------------------------------------------------------------- every forgery
UIDS = (-1, R, K, J, I, A)


def forgeries():
    """Every (sender, type, to, uid_k, uid_j, b0, b1) over the five robots and uid -1 that is
    not valid in the state `bus()` is in after R's request to J (J has not passed the token on):
    only J's answer to R, J's first ring message to I (a loop's [R, 0, 0, 0] or a leg's
    [R, I, 0, 1], I the only other robot of curve 0) and a request by R or K are valid."""
    for sender, kind, to, k, j, b0, b1 in itertools.product(
            (R, K, J, I, A), (MsgType.REPLY, MsgType.RING, MsgType.CLAIM, MsgType.REQUEST),
            UIDS, UIDS, UIDS, (False, True), (False, True)):
        valid = {
            MsgType.REPLY: sender == J and to == R and k == R and j == J,  # J may answer R
            MsgType.RING: sender == J and k == R and to == I and not b0 and (
                (j == 0 and not b1) or (j == I and b1)),
            MsgType.REQUEST: (sender in (R, K) and k == sender and j == -1
                              and not (b0 or b1) and to not in (-1, sender)),
            MsgType.CLAIM: False,  # curve 0 holds robots within range of every claimer
        }[kind]
        if not valid:
            yield sender, kind, to, k, j, b0, b1


def test_forged_messages_change_nothing():
    """Each forged REPLY, RING, CLAIM and REQUEST, from admitted and waiting robots alike,
    leaves assignment, refusals, attempts and message counts as they were."""
    checked = 0
    for msg in forgeries():
        b = bus()
        send(b, 1, (R, MsgType.REQUEST, J, R, -1, False, False))
        before, malformed = state(b), b.counters.malformed
        inbox = send(b, 2, msg)
        assert state(b) == before, msg
        assert inbox[..., 0].sum() == 0, f"{msg} was delivered"
        assert b.counters.malformed == malformed + 1, msg
        checked += 1
    assert checked > 17000


def test_the_valid_exchange_still_works_after_forgeries():
    """The count-carrying ring of the safe protocol, with forgeries mixed in at every step."""
    b = bus()
    b.capacities[:] = 3
    send(b, 1, (R, MsgType.REQUEST, J, R, -1, False, False))
    send(b, 2, (J, MsgType.RING, I, R, 0, False, False), (K, MsgType.RING, J, R, 1, False, False))
    send(b, 3, (I, MsgType.RING, J, R, 1, False, False), (A, MsgType.REPLY, R, R, A, True, True))
    assert b.open[R].rings == 2 and b.open[R].messages == 3
    send(b, 4, (J, MsgType.REPLY, R, R, J, True, True), (K, MsgType.CLAIM, -1, -1, -1, False, False))
    assert b.assigned[R] == 0 and b.assigned[K] == -1
    assert b.closed[-1].outcome == "admitted" and b.closed[-1].messages == 4


SIX = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [0.3, 0.0], [0.4, 0.0], [0.5, 0.0]])


def leg_bus() -> MessageBus:
    """Six slots: requester 0, robots 1-4 on curve 0, robot 5 on curve 1."""
    b = MessageBus(6, np.array([6, 6]), comm_radius=0.5, n_inbox=8, claim_tolerance=0.05,
                   protocol="safe", referee=False)
    b.assigned[1:] = [0, 0, 0, 0, 1]
    return b


def send6(b, step, *msgs):
    """`send` by the six robots at `SIX`."""
    return send(b, step, *msgs, pos=SIX)


RING = MsgType.RING


def test_a_one_leg_pass_is_checked_hop_by_hop_out_and_back():
    """j = 1 looks for 4 on a leg 1 -> 2 -> 3 -> 4 and back: each forged variant of each hop
    (a wrong uid looked for, a robot revisited, a count or found bit that is not the leg's, a
    way back that is not the way out, a loop token mixed in) is malformed and changes nothing;
    the honest messages go through, 2 (n - 1) rings for n = 4."""
    b = leg_bus()
    send6(b, 1, (0, MsgType.REQUEST, 1, 0, -1, False, False))
    forged_first = [(1, RING, 2, 0, 1, False, True), (1, RING, 2, 0, 5, False, True),
                    (1, RING, 2, 0, 0, False, True), (1, RING, 2, 0, 7, False, True),
                    (1, RING, 2, 0, 4, True, True)]
    honest = [(1, RING, 2, 0, 4, False, True), (2, RING, 3, 0, 4, False, True),
              (3, RING, 4, 0, 4, False, True), (4, RING, 3, 0, 1, True, True),
              (3, RING, 2, 0, 2, True, True), (2, RING, 1, 0, 3, True, True)]
    forged = {0: forged_first,
              1: [(2, RING, 1, 0, 4, False, True), (2, RING, 3, 0, 3, False, True),
                  (2, RING, 3, 0, 1, False, False), (2, RING, 1, 0, 1, True, True)],
              2: [(3, RING, 4, 0, 4, True, False)],
              3: [(4, RING, 3, 0, 1, True, False), (4, RING, 2, 0, 1, True, True),
                  (4, RING, 3, 0, 2, True, True), (4, RING, 1, 0, 4, False, True)],
              4: [(3, RING, 2, 0, 1, True, True), (3, RING, 4, 0, 2, True, True)],
              5: [(2, RING, 1, 0, 3, True, False), (2, RING, 3, 0, 3, True, True)]}
    step = 2
    for i, msg in enumerate(honest):
        for bad in forged[i]:
            before, malformed = state(b), b.counters.malformed
            inbox = send6(b, step, bad)
            step += 1
            assert state(b) == before and inbox[..., 0].sum() == 0, bad
            assert b.counters.malformed == malformed + 1, bad
        inbox = send6(b, step, msg)
        step += 1
        assert inbox[msg[2], 0, 0] == 1.0, msg
    assert b.open[0].rings == 6 and b.open[0].messages == 7
    after = state(b)
    send6(b, step, (1, RING, 2, 0, 5, True, True))  # nothing goes back beyond j
    assert state(b) == after
    send6(b, step + 1, (1, MsgType.REPLY, 0, 0, 1, True, True))
    assert b.assigned[0] == 0 and b.closed[-1].messages == 8


def test_a_leg_that_ends_elsewhere_says_so():
    """The end robot's found bit must be false when it is not the robot looked for."""
    b = leg_bus()
    send6(b, 1, (0, MsgType.REQUEST, 1, 0, -1, False, False))
    send6(b, 2, (1, RING, 2, 0, 4, False, True))
    send6(b, 3, (2, RING, 1, 0, 1, True, True))  # 2 claims to be 4
    assert b.open[0].rings == 1 and b.counters.malformed == 1
    send6(b, 4, (2, RING, 1, 0, 1, True, False))
    assert b.open[0].rings == 2


def test_safe_claims_need_an_empty_curve():
    b = bus()
    b.assigned[:] = -1
    send(b, 1, (R, MsgType.CLAIM, -1, -1, -1, False, False))
    assert b.assigned[R] == 0 and b.closed[-1].outcome == "claimed"
    far = POS.copy()
    far[K] = (5.0, 0.0)  # nobody admitted within range of K, but curve 0 is not empty
    for protocol, admitted in (("safe", -1), ("paper", 0)):
        b = bus(protocol)
        send(b, 1, (K, MsgType.CLAIM, -1, -1, -1, False, False), pos=far)
        assert b.assigned[K] == admitted


def test_busy_reply_only_in_the_safe_protocol():
    for protocol, outcome in (("safe", "busy"), ("paper", None)):
        b = bus(protocol)
        send(b, 1, (R, MsgType.REQUEST, J, R, -1, False, False))
        send(b, 2, (J, MsgType.REPLY, R, R, J, False, True))
        assert (b.closed[-1].outcome if b.closed else None) == outcome
        assert not b.refused.any() and b.assigned[R] == -1


def test_referee_overrides_a_grant_beyond_n():
    b = bus(referee=True)
    b.capacities[:] = 2  # curve 0 full with J and I
    send(b, 1, (R, MsgType.REQUEST, J, R, -1, False, False))
    inbox = send(b, 2, (J, MsgType.REPLY, R, R, J, True, True))
    assert b.assigned[R] == -1 and b.refused[R, 0]
    assert b.counters.referee_overrides == b.counters.referee_rejected == 1
    assert inbox[R, 0, 6] == 0.0  # R reads the refusal


# ---------------------------------------------------------------------- radio and config
@pytest.mark.parametrize("key, value", [
    ("message_loss", -0.1), ("message_loss", 1.0), ("message_loss", float("nan")),
    ("message_loss", "0.1"), ("message_delay", -1), ("message_delay", 1.5),
    ("referee", 1), ("protocol", "short"),
])
def test_bad_radio_config_names_the_key(key, value):
    with pytest.raises(ValueError, match=key):
        CurveTrackingEnv(**{key: value})


def test_delay_holds_messages_and_loss_drops_them_reproducibly():
    b = MessageBus(5, np.array([3, 3]), 0.5, 8, 0.05, delay=2)
    b.assigned[[J, I, A]] = [0, 0, 1]
    assert send(b, 1, (R, MsgType.REQUEST, J, R, -1, False, False))[J, 0, 0] == 0.0
    assert send(b, 2)[J, 0, 0] == 0.0
    assert send(b, 3)[J, 0, 0] == 1.0 and R in b.open

    def lost(seed):
        b = MessageBus(5, np.array([3, 3]), 0.5, 8, 0.05, loss=0.3,
                       rng=np.random.default_rng(seed))
        b.assigned[[J, I, A]] = [0, 0, 1]
        for step in range(200):
            send(b, step, (R, MsgType.REQUEST, J, R, -1, False, False))
        return b.counters.lost

    assert lost(1) == lost(1) and 30 < lost(1) < 90 and lost(1) != lost(2)


# ---------------------------------------------------------------------- the safe protocol
@pytest.mark.parametrize("seed", range(5))
def test_safe_protocol_without_referee(seed):
    """Two curves, joins and leaves, three joiners at once, the referee off: never more than N
    on a curve, no refusal while a curve had room throughout the attempt, <= 2n messages."""
    t = Tally()
    episode(seed, "safe", t)
    print(f"\n[seed {seed}] admissions={t.admissions} refusals={t.refusals} "
          f"undecided={t.undecided}/{t.robots} max msgs/2n={max(t.ratios, default=0):.2f}")
    assert t.admissions >= 5
    assert t.episodes_over == 0 and t.over_grants == 0
    assert t.false_refusals == 0
    assert max(t.ratios) <= 1.0
    assert t.overrides == 0  # the referee is off: nothing counted


# ---------------------------------------------------------------------- the safe requester
BUSY = (MsgType.REPLY, 4, 7, 4, 0, 1)
"""robot 4's busy answer to requester 7 (protocol 'safe')"""


def answered_busy(p, t: float, curve: int = 0, uid: int = 7):
    """Requester `uid` of memory p, waiting for robot 4 on `curve`, gets a busy answer at t [s]."""
    p.waiting_since, p.waiting_for, p.waiting_curve = t, 4, curve
    return p.step(view(uid=uid, admitted=False, distance=0.15, obs_target=curve,
                       nb=[(4, 0.3, 0.1, curve, 1)], inbox=[(BUSY[0], 4, uid, 4, 0, 1)]), t)


def test_requesters_answered_busy_at_the_same_step_wait_differently():
    """Three requesters of equal uid mod 3 (their passes collided, so they are answered at the
    same step) wait different back-offs, from BACKOFF_FACTORS, and the compiled path hashes
    the same slots (`tests/test_reference_fastpath.py` checks the actions)."""
    waits = set()
    for uid in (4, 10, 13):
        p = proto()
        answered_busy(p, 2.0, uid=uid)
        waits.add(round((p.busy_until - 2.0) / ((3 + 3) * p.preset.hop_timeout), 9))
    assert len(waits) == 3 and waits <= set(BACKOFF_FACTORS)
    keys = [(u, s) for u in range(0, 300, 7) for s in range(0, 50_000, 331)]
    assert [backoff_slot(*k) for k in keys] == [_backoff_slot(*k) for k in keys]
    assert {backoff_slot(*k) for k in keys} == set(range(len(BACKOFF_FACTORS)))


def test_a_busy_answer_is_followed_by_the_back_off_alone():
    """After a busy answer the requester asks again when its back-off ends, not claim_retry
    after the answer (N = 3: the back-off is at most 6 h 2 = 0.6 s < claim_retry)."""
    p = proto()
    answered_busy(p, 1.0)
    assert p.busy_until - 1.0 < EPUCK.claim_retry
    d = p.step(view(uid=7, admitted=False, distance=0.15, nb=[(4, 0.3, 0.1, 0, 1)]),
               p.busy_until)
    assert msg_of(d) == (MsgType.REQUEST, 4, 7)


def test_a_requester_that_gave_up_every_curve_asks_them_in_turn():
    """Busy answers give curve 0 up (curve 1 next), then curve 1: no curve is left, so it asks
    curve 0 again -- and after curve 0 once more, curve 1 (not curve 0 for good)."""
    p, t = proto(), 0.0
    for curve, then in ((0, 1), (1, 0), (0, 1), (1, 0)):
        for _ in range(BUSY_GIVE_UP):
            answered_busy(p, t, curve)
            t += 0.1
        assert p.target_curve() == then and p.gave_up == {curve}
    assert p.retry_at is None and not p.busy_count


def test_a_refusal_goes_twice_and_the_bus_drops_the_copy():
    """j counts a full ring (a loop back with n = N = 3) and refuses k twice in a row, so a lost
    refusal costs no count; when the first arrives the bus drops the copy as malformed (the
    attempt is closed) and nothing changes."""
    p = proto()
    d = p.step(view(uid=J, ring=(I, A), inbox=[(MsgType.REQUEST, R, R, -1, 0, 0)]), 0.0)
    assert (d.message.type, d.message.to, d.message.uid_j) == (MsgType.RING, I, 0)
    d = p.step(view(uid=J, ring=(I, A), inbox=[(MsgType.RING, A, R, 2, 0, 0)]), 0.05)
    refusal = (MsgType.REPLY, R, R, J, True, False)
    assert (d.message.type, d.message.to, d.message.uid_k, d.message.uid_j, d.message.b0,
            d.message.b1) == refusal
    d = p.step(view(uid=J, ring=(I, A)), 0.1)
    assert (d.message.type, d.message.to, d.message.uid_k, d.message.uid_j, d.message.b0,
            d.message.b1) == refusal
    b = bus()
    assert send(b, 1, (R, MsgType.REQUEST, J, R, -1, False, False))[J, 0, 0] == 1.0
    assert send(b, 2, (J, MsgType.REPLY, R, R, J, True, False))[R, 0, 0] == 1.0  # the first
    before, malformed = state(b), b.counters.malformed
    assert send(b, 3, (J, MsgType.REPLY, R, R, J, True, False))[R, 0, 0] == 0.0  # the copy
    assert state(b) == before and b.counters.malformed == malformed + 1
    assert b.refused[R, 0] and b.counters.outcomes["refused"] == 1


def test_copies_of_ring_messages_and_grants_count_once():
    """With `Preset.repeats` = 2 a ring robot sends each ring message, and j each reply (a grant,
    busy), twice on consecutive steps. The bus delivers a copy only where its original
    was lost: a copy after a delivered original is malformed and changes nothing, so a pass
    counts each robot once and a grant admits once (4 messages: request, 2 rings, reply)."""
    p = RobotProtocol(get("epuck", protocol="safe", repeats=2), 2, claim_tolerance=0.05,
                      control_dt=0.05, capacities=(3, 3), comm_radius=0.5, was_admitted=True)
    assert p.preset.hop_timeout == pytest.approx(0.1)  # (delay 0 + 2 copies) control steps
    out = [msg_of_full(p.step(view(uid=J, ring=(I, I), inbox=[(MsgType.REQUEST, R, R, -1, 0, 0)]),
                              0.0))]
    out.append(msg_of_full(p.step(view(uid=J, ring=(I, I)), 0.05)))
    assert out == [(MsgType.RING, I, R, 0, False, False)] * 2
    grant = (MsgType.REPLY, R, R, J, True, True)
    out = [msg_of_full(p.step(view(uid=J, ring=(I, I), inbox=[(MsgType.RING, I, R, 1, 0, 0)]),
                              0.1))]
    out.append(msg_of_full(p.step(view(uid=J, ring=(I, I)), 0.15)))
    assert out == [grant, grant]
    q = RobotProtocol(get("epuck", protocol="safe", repeats=2), 2, claim_tolerance=0.05,
                      control_dt=0.05, capacities=(3, 3), comm_radius=0.5, was_admitted=True)
    far = (0.6, 0.6)  # a ring of two, J out of I's reach: only the lower uid counts it, I busy
    busy = [msg_of_full(q.step(view(uid=I, ring=(J, J), gaps=far,
                                    inbox=[(MsgType.REQUEST, K, K, -1, 0, 0)]), 0.0))]
    busy += [msg_of_full(q.step(view(uid=I, ring=(J, J), gaps=far), t)) for t in (0.05, 0.1)]
    assert busy == [(MsgType.REPLY, K, K, I, False, True)] * 2 + [(MsgType.NONE, -1, -1, -1,
                                                                   False, False)]
    b = bus()
    assert send(b, 1, (R, MsgType.REQUEST, J, R, -1, False, False))[J, 0, 0] == 1.0
    for step, hop in ((2, (J, RING, I, R, 0, False, False)), (4, (I, RING, J, R, 1, False, False)),
                      (6, (J, MsgType.REPLY, R, R, J, True, True))):
        assert send(b, step, hop)[hop[2], 0, 0] == 1.0  # the original, delivered
        before, malformed = state(b), b.counters.malformed
        assert send(b, step + 1, hop)[hop[2], 0, 0] == 0.0  # its copy
        assert state(b) == before and b.counters.malformed == malformed + 1, hop
    assert b.assigned[R] == 0 and b.closed[-1].messages == 4
    b = bus()  # the original of each hop lost: its copy goes through, counted once
    send(b, 1, (K, MsgType.REQUEST, J, K, -1, False, False))
    for step, hop in ((3, (J, RING, I, K, 0, False, False)), (5, (I, RING, J, K, 1, False, False)),
                      (7, (J, MsgType.REPLY, K, K, J, True, True))):
        assert send(b, step, hop)[hop[2], 0, 0] == 1.0
    assert b.assigned[K] == 0 and b.closed[-1].messages == 4


def test_with_copies_the_higher_uid_of_a_ring_of_two_counts_with_a_loop():
    """A ring of two {J, I} (J < I), each in the other's reach: with one copy (a radio without
    loss) I answers busy, as before; with `Preset.repeats` = 2 it starts a loop through J
    (which touches J, so it is serial with J's counts) and grants on n = 2 when it comes back
    from J."""
    def robot(copies):
        return RobotProtocol(get("epuck", protocol="safe", repeats=copies), 2,
                             claim_tolerance=0.05, control_dt=0.05, capacities=(3, 3),
                             comm_radius=0.5, was_admitted=True)
    ask = [(MsgType.REQUEST, K, K, -1, 0, 0)]
    one = robot(1).step(view(uid=I, ring=(J, J), inbox=ask), 0.0)
    assert msg_of_full(one) == (MsgType.REPLY, K, K, I, False, True)
    p = robot(2)
    assert msg_of_full(p.step(view(uid=I, ring=(J, J), inbox=ask), 0.0)) == (
        MsgType.RING, J, K, 0, False, False)
    p.step(view(uid=I, ring=(J, J)), 0.05)  # the copy
    back = p.step(view(uid=I, ring=(J, J), inbox=[(MsgType.RING, J, K, 1, 0, 0)]), 0.1)
    assert msg_of_full(back) == (MsgType.REPLY, K, K, I, True, True)


def msg_of_full(d) -> tuple:
    m = d.message
    return (m.type, m.to, m.uid_k, m.uid_j, m.b0, m.b1)


def msg_of(d) -> tuple:
    return (d.message.type, d.message.to, d.message.uid_k)


def test_paper_protocol_over_grants_without_referee():
    """The measurement can fail: the paper's local gap test puts more than N on a curve."""
    t = Tally()
    for seed in range(3):
        episode(seed, "paper", t)
    assert t.episodes_over >= 1
