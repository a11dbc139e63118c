"""The compiled message bus against its Python oracle (`tests/bus_oracle.py`) on random streams.

Each stream mixes random (mostly malformed) messages with messages built from the oracle's open
attempts (answers, ring hops of loops and legs out and back, with wrong fields now and then),
requests and claims, over one to three arenas of a shared bus, both protocols, the referee on
and off, message loss (per-arena generators, one of them shared by two arenas) and delay, robots
that die, leave and are forgotten. After every call both buses must agree bitwise: inboxes,
links, messages sent, counters, admission state, open and closed attempts.
"""

from __future__ import annotations

import numpy as np
import pytest

from curve_env.comms import MessageBus
from curve_env.spaces import DecodedActions, MsgType
from tests.bus_oracle import OracleBus

S, C = 8, 2
"""slots and curves per arena"""


def _gens(seed: int, arenas: int, shared: bool) -> list[np.random.Generator]:
    gens = [np.random.default_rng(seed + b) for b in range(arenas)]
    if shared and arenas > 1:
        gens[1] = gens[0]  # one generator for two arenas: draws interleave in row order
    return gens


def _pair(protocol: str, referee: bool, loss: float, delay: int, arenas: int, seed: int,
          shared: bool):
    caps = np.random.default_rng(seed).integers(2, 5, C * arenas)
    buses = []
    for _ in range(2):
        if arenas == 1 and not shared:
            kw = {"rng": np.random.default_rng(seed)}
        else:
            kw = {"rng": _gens(seed, arenas, shared), "rng_slots": S}
        cls = OracleBus if not buses else MessageBus
        buses.append(cls(S * arenas, caps.copy(), 0.5, 3, 0.05, protocol=protocol,
                         referee=referee, loss=loss, delay=delay, **kw))
    return buses


def _same(oracle: OracleBus, bus: MessageBus, where: str) -> None:
    assert oracle.assigned.tolist() == bus.assigned.tolist(), where
    assert oracle.refused.tolist() == bus.refused.tolist(), where
    assert oracle.counters == bus.counters, where
    assert list(oracle.open.items()) == list(bus.open.items()), where
    assert list(oracle.closed) == list(bus.closed), where


def _message(rng, oracle: OracleBus, me: int, rows: int, protocol: str, alive):
    """(type, to, uid_k, uid_j, b0, b1) from `me` (a global row), or None (nothing sent)."""
    base = me // S * S
    mine = int(rng.integers(base, base + S))
    arena = np.arange(base, base + S)
    arena = arena[alive[arena] | (rng.random(S) < 0.1)]  # recipients mostly alive
    bits = bool(rng.integers(2)), bool(rng.integers(2))
    pick = rng.random()
    if pick < 0.15:  # anything
        return (int(rng.integers(1, 5)), int(rng.integers(-1, rows)), int(rng.integers(-1, rows)),
                int(rng.integers(-1, S + 1)), *bits)
    if pick < 0.23:
        return (int(MsgType.CLAIM), -1, -1, -1, False, False)
    if me in oracle.open and rng.random() < 0.9:  # waiting for an answer
        return None
    held = [a for a in oracle.open.values() if a.holder == me or a.uid_j == me]
    if not held:
        if oracle.assigned[me] >= 0 and rng.random() < 0.9:
            return None
        on = arena[oracle.assigned[arena] >= 0]
        to = int(rng.choice(on)) if on.size and rng.random() < 0.8 else mine
        return (int(MsgType.REQUEST), to, me, -1, False, False) if rng.random() < 0.5 else None
    a = held[int(rng.integers(len(held)))]
    if a.uid_j == me and (a.curve < 0 or rng.random() < 0.15):
        return (int(MsgType.REPLY), a.uid_k, a.uid_k, me, *bits)
    if a.holder != me:
        return None
    on = [int(r) for r in arena[oracle.assigned[arena] == a.curve] if r != me and r not in a.leg]
    nxt = int(rng.choice(on)) if on and rng.random() < 0.85 else mine
    if protocol == "paper":
        return (int(MsgType.RING), nxt, a.uid_k, a.uid_j, bool(rng.integers(2)),
                bool(rng.random() < 0.1))
    if a.leg and (a.leg_back > 0 or (a.leg_back < 0 and rng.random() < 0.4)):  # back
        at = len(a.leg) - 1 if a.leg_back < 0 else a.leg_back
        to = a.leg[at - 1] if rng.random() < 0.9 else mine
        found = a.leg[-1] == a.leg_find
        c = len(a.leg) - at if rng.random() < 0.9 else int(rng.integers(0, S))
        return (int(MsgType.RING), to, a.uid_k, c, True, found if rng.random() < 0.9 else not found)
    if a.leg or (rng.random() < 0.5 and not a.count):  # out
        if a.leg:
            x = a.leg_find - base if rng.random() < 0.95 else int(rng.integers(-1, S + 1))
        else:
            x = (int(rng.choice(on)) - base if on and rng.random() < 0.8
                 else int(rng.integers(-1, S + 1)))
        return (int(MsgType.RING), nxt, a.uid_k, x, False, True)
    return (int(MsgType.RING), nxt, a.uid_k, a.count if rng.random() < 0.9 else 0, False, False)


def _run(protocol, referee, loss, delay, arenas, seed, shared, steps):
    rng = np.random.default_rng(1000 + seed)
    oracle, bus = _pair(protocol, referee, loss, delay, arenas, seed, shared)
    rows = S * arenas
    curve = (rng.random(rows) < 0.2) + np.arange(rows) // S * C  # mostly each arena's curve 0
    start = np.where(rng.random(rows) < 0.7, curve, -1)
    oracle.assigned[:] = bus.assigned[:] = start
    alive = rng.random(rows) < 0.9
    for step in range(steps):
        if rng.random() < 0.1:
            alive ^= rng.random(rows) < 0.15
        slots = np.flatnonzero(alive)
        n = slots.size
        z = np.zeros(n, dtype=np.int64)
        dec = DecodedActions(motion=np.zeros((n, 2)), target=z - 1, msg_type=z.copy(),
                             to=z - 1, uid_k=z - 1, uid_j=z - 1, b0=np.zeros(n, bool),
                             b1=np.zeros(n, bool))
        for r, me in enumerate(slots):
            msg = _message(rng, oracle, int(me), rows, protocol, alive)
            if msg is not None and rng.random() < 0.7:
                (dec.msg_type[r], dec.to[r], dec.uid_k[r], dec.uid_j[r], dec.b0[r],
                 dec.b1[r]) = msg
        pos = rng.uniform(0.0, 0.45, (n, 2))
        target = np.where(rng.random(n) < 0.9, rng.integers(0, C, n) + slots // S * C, -1)
        dist = rng.uniform(-0.08, 0.08, n)
        a = oracle.step(step, slots, pos, dec, target, dist)
        b = bus.step(step, slots, pos, dec, target, dist)
        where = f"step {step}"
        assert np.array_equal(a.inbox, b.inbox) and a.inbox.dtype == b.inbox.dtype, where
        assert a.sent.tolist() == b.sent.tolist(), where
        assert a.links.tolist() == b.links.tolist(), where
        assert oracle.counts().tolist() == bus.counts().tolist(), where
        _same(oracle, bus, where)
        if rng.random() < 0.15:  # some leave, some of them come back at once
            gone = rng.choice(slots, size=min(2, n), replace=False) if n else slots
            oracle.leave(gone)
            bus.leave(gone)
            alive[gone] = rng.random(gone.size) < 0.5
            _same(oracle, bus, f"leave after {step}")
        if rng.random() < 0.02:
            b_ = int(rng.integers(arenas))
            fresh = np.arange(b_ * S, (b_ + 1) * S)
            oracle.forget(fresh)
            bus.forget(fresh)
            _same(oracle, bus, f"forget after {step}")
    return oracle


@pytest.mark.parametrize("protocol", ["safe", "paper"])
@pytest.mark.parametrize("referee", [False, True])
@pytest.mark.parametrize("loss, delay, arenas, shared", [
    (0.0, 0, 1, False), (0.0, 0, 3, False), (0.2, 0, 1, False), (0.2, 0, 3, False),
    (0.2, 2, 3, True),
    (0.0, 1, 3, False),
])
def test_compiled_bus_matches_the_oracle(protocol, referee, loss, delay, arenas, shared):
    for seed in range(3):
        oracle = _run(protocol, referee, loss, delay, arenas, seed, shared, steps=250)
        c = oracle.counters
        assert c.delivered > 0 and c.malformed > 0 and sum(c.outcomes.values()) > 0
        if loss:
            assert c.lost > 0


def test_streams_reach_every_exchange():
    """The streams above are not all malformed: admissions, refusals, loops and legs occur."""
    outcomes = {}
    rings = 0
    legs, loops = [], []
    for seed in range(3):
        oracle = _run("safe", False, 0.0, 0, 3, seed, False, steps=250)
        for k, v in oracle.counters.outcomes.items():
            outcomes[k] = outcomes.get(k, 0) + v
        rings += sum(a.rings for a in oracle.closed)
        legs += [a for a in oracle.closed if a.leg]
        loops += [a for a in oracle.closed if a.count]
    assert any(len(a.leg) > 2 for a in legs) and any(a.leg_back >= 0 for a in legs)
    assert any(a.count > 1 for a in loops)
    assert all(outcomes[k] > 0 for k in ("admitted", "refused", "busy", "not_on_curve",
                                         "abandoned", "claimed")), outcomes
    assert rings > 0


@pytest.mark.parametrize("protocol, loss, delay", [("safe", 0.1, 1), ("paper", 0.2, 0)])
def test_batched_env_with_the_oracle_bus_is_the_same(monkeypatch, protocol, loss, delay):
    """The batched env driven by `ReferencePolicy` (joins, leaves, arenas restarting) gives the
    same observations, rewards and attempts with the compiled bus as with the oracle."""
    import dataclasses

    import curve_env
    from baselines import ReferencePolicy
    from curve_env import pipeline

    cfg = {"curves": ["circle"], "n_robots": 8, "max_robots": 10, "max_cycles": 150,
           "protocol": protocol, "message_loss": loss, "message_delay": delay,
           "schedule": [{"t": 2.0, "add": 2}, {"t": 4.0, "remove": 2}]}
    runs = []
    for cls in (MessageBus, OracleBus):
        monkeypatch.setattr(pipeline, "MessageBus", cls)
        env = curve_env.batched_env(4, **cfg)
        obs, _ = env.reset(seed=2)
        policy = ReferencePolicy(env)
        trace = []
        for _ in range(170):
            obs, reward, *_ = env.step(policy(obs))
            trace.append((obs.copy(), reward.copy()))
        bus = env._pipe.bus
        assert isinstance(bus, cls)
        runs.append((trace, repr(bus.counters), bus.arena_counters().tolist(),
                     [dataclasses.astuple(a) for a in bus.closed], list(bus.open.items())))
        env.close()
    (trace_a, *rest_a), (trace_b, *rest_b) = runs
    for (oa, ra), (ob, rb) in zip(trace_a, trace_b):
        assert np.array_equal(oa, ob) and np.array_equal(ra, rb)
    assert rest_a == rest_b
    assert "admitted" in rest_a[0] and rest_a[2]


def test_refused_flags_take_each_arenas_own_curves():
    """The refused flags of B arenas of S slots and C curves are (B S, C), local curve indices:
    memory linear in the arenas (a (B S, B C) matrix was 12.6 MB at 1,024 arenas and 4 GB at
    65,536 of one robot), and a refusal in arena b sets its robot's local column only."""
    B, S, C = 5, 3, 2
    j, k, c = 3 * S + 1, 3 * S + 2, 3 * C + 1  # arena 3: j admitted to its second curve
    slots, pos = np.array([j, k]), np.array([[0.0, 0.0], [0.1, 0.0]])

    def one(kind, to, uid_k, uid_j, sender):
        z = np.full(2, -1, dtype=np.int64)
        dec = DecodedActions(motion=np.zeros((2, 2)), target=z.copy(),
                             msg_type=np.zeros(2, dtype=np.int64), to=z.copy(), uid_k=z.copy(),
                             uid_j=z.copy(), b0=np.zeros(2, bool), b1=np.zeros(2, bool))
        dec.msg_type[sender], dec.to[sender] = int(kind), to
        dec.uid_k[sender], dec.uid_j[sender] = uid_k, uid_j
        dec.b0[sender] = kind == MsgType.REPLY
        return dec

    for cls in (MessageBus, OracleBus):
        bus = cls(B * S, np.tile([2, 3], B), 0.5, 4, 0.05,
                  rng=[np.random.default_rng(b) for b in range(B)], rng_slots=S)
        assert bus.refused.shape == (B * S, C)
        bus.assigned[j] = c
        target, dist = np.array([c, c]), np.zeros(2)
        bus.step(0, slots, pos, one(MsgType.REQUEST, j, k, -1, 1), target, dist)
        bus.step(1, slots, pos, one(MsgType.REPLY, k, k, j, 0), target, dist)
        assert bus.refused[k].tolist() == [False, True], cls
        assert not np.delete(bus.refused, k, axis=0).any(), cls
        assert bus.counters.outcomes["refused"] == 1, cls
