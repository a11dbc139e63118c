"""curve_env.disc_world.DiscStack: B arenas in one compiled call, each bitwise its own DiscWorld."""

from __future__ import annotations

import numpy as np
import pytest

from curve_env.disc_world import DiscStack, DiscWorld
from curve_env.physics import World
from curve_env.robot import RobotParams
from curve_env.worlds import ADD_CHUNK, add_robots

P = RobotParams()
ARENA = (0.6, 0.5)
"""a small arena [m]: 20 robots in it touch each other and the walls"""
SLOTS = 24


def clear_poses(rng: np.random.Generator, taken: np.ndarray, k: int) -> np.ndarray:
    """Up to k positions (m, 2) [m] in `ARENA` clear of `taken` (n, 2) and of each other."""
    out: list[np.ndarray] = []
    for p in rng.uniform(P.radius, np.array(ARENA) - P.radius, (400, 2)):
        others = np.concatenate([taken, np.reshape(out, (-1, 2))])
        if len(out) < k and np.all(np.linalg.norm(others - p, axis=1) >= 2.0 * P.radius):
            out.append(p)
    return np.reshape(out, (-1, 2))


def commands(rng: np.random.Generator, n: int, actuation: str) -> np.ndarray:
    """(n, 2) random commands beyond the limits (unicycle (v, omega), holonomic (ax, ay))."""
    if actuation == "unicycle":
        return rng.uniform(-1.5, 1.5, (n, 2)) * [P.max_speed, P.max_omega]
    return rng.uniform(-1.5, 1.5, (n, 2)) * P.max_accel


@pytest.mark.parametrize("actuation", ["unicycle", "holonomic"])
def test_every_arena_is_its_own_world_bitwise(actuation):
    """Crowded arenas (one of them empty for a while) stepped together give, step by step,
    each arena's DiscWorld positions, headings, velocities and contact counts bitwise, through
    joins, leaves and a restart."""
    B = 4
    rng = np.random.default_rng(5)
    kw = {"n_slots": SLOTS, "arena": ARENA, "actuation": actuation}
    stack = DiscStack(P, n_arenas=B, **kw)
    worlds = [DiscWorld(P, **kw) for _ in range(B)]

    def add(b: int, k: int) -> None:
        free = np.setdiff1d(np.arange(SLOTS), worlds[b].slots)[:k]
        pos = clear_poses(rng, worlds[b].live().position, free.size)
        head = rng.uniform(-np.pi, np.pi, len(pos))
        stack.add(b, free[:len(pos)], pos, head)
        worlds[b].add(free[:len(pos)], pos, head)

    for b in range(B - 1):  # the last arena starts empty
        add(b, 20)
    contacts = 0
    for k in range(120):
        n = sum(w.slots.size for w in worlds)
        cmd = commands(rng, n, actuation)
        stack.step(cmd)
        start = 0
        for w in worlds:
            w.step_live(cmd[start:start + w.slots.size])
            start += w.slots.size
        m = stack.live()
        for b, w in enumerate(worlds):
            st, rows = w.live(), m.arena == b
            assert st.slots.tobytes() == m.slot[rows].tobytes()
            assert stack.slots(b).tobytes() == st.slots.tobytes()
            assert stack.positions(b).tobytes() == st.position.tobytes()
            for f in ("position", "heading", "velocity", "angular_velocity", "robot_contacts",
                      "wall_contacts"):
                assert getattr(m, f)[rows].tobytes() == getattr(st, f).tobytes(), (k, b, f)
        contacts += int(m.robot_contacts.sum())
        if k == 30:
            add(B - 1, 12)
        if k % 20 == 10:
            for b, w in enumerate(worlds):
                gone = rng.choice(w.slots, min(3, w.slots.size), replace=False)
                stack.remove(b, gone)
                w.remove(gone)
        if k % 20 == 15:
            for b in range(B):
                add(b, 3)
        if k == 60:
            stack.restart(1)
            worlds[1].close()
            worlds[1] = DiscWorld(P, **kw)
            add(1, 15)
    sub = stack.live(np.array([0, 2]))
    assert set(sub.arena.tolist()) == {0, 2}
    assert contacts > 500  # the arenas were crowded: contacts were compared too


def test_stack_rejects_bad_input_naming_it():
    with pytest.raises(ValueError, match="n_arenas"):
        DiscStack(P, n_arenas=0, n_slots=2)
    with pytest.raises(ValueError, match="n_slots"):
        DiscStack(P, n_arenas=2, n_slots=0)
    stack = DiscStack(P, n_arenas=2, n_slots=3)
    stack.add(1, np.array([2]), np.array([[0.5, 0.5]]), np.array([0.0]))
    with pytest.raises(ValueError, match="slot 2 is occupied"):
        stack.add(1, np.array([2]), np.array([[1.0, 1.0]]), np.array([0.0]))
    with pytest.raises(ValueError, match="slot 0 is empty"):
        stack.remove(1, np.array([0]))
    with pytest.raises(ValueError, match="overlaps"):
        stack.add(1, np.array([0]), np.array([[0.52, 0.5]]), np.array([0.0]))
    with pytest.raises(ValueError, match="slot 2: non-finite command"):
        stack.step(np.array([[np.nan, 0.0]]))


def test_add_robots_hands_over_chunks_in_order():
    calls = []
    k = 2 * ADD_CHUNK + 3
    slots, pos, head = np.arange(k), np.zeros((k, 2)), np.zeros(k)
    add_robots(lambda s, p, h: calls.append((s, p.shape, h.shape)), slots, pos, head)
    assert [c[0].size for c in calls] == [ADD_CHUNK, ADD_CHUNK, 3]
    assert np.concatenate([c[0] for c in calls]).tolist() == slots.tolist()
    assert all(c[1] == (c[0].size, 2) and c[2] == (c[0].size,) for c in calls)


def test_add_many_and_remove_many_are_add_and_remove_per_arena():
    """`add_many` gives bitwise the records `add` gives arena by arena, and adds nothing (False)
    where a check of `add` would fail (occupied, out of the arena, overlapping a live or a new
    robot of its own arena, not one of another arena's); `remove_many` removes per arena and
    lets `remove` raise for a faulty arena."""
    rng = np.random.default_rng(3)
    one, many = (DiscStack(P, n_arenas=3, n_slots=SLOTS, arena=ARENA) for _ in range(2))
    for b in range(3):
        one.add(b, np.arange(4), clear_poses(rng, np.zeros((0, 2)), 4), rng.uniform(-3, 3, 4))
        many.add(b, np.arange(4), one.positions(b), one._rec[b * SLOTS:b * SLOTS + 4, 0])
    arenas, slots, pos, head = [], [], [], []
    for b in (0, 2):
        p = clear_poses(rng, one.positions(b), 3)
        h = rng.uniform(-3, 3, len(p))
        one.add(b, np.arange(4, 4 + len(p)), p, h)
        arenas += [b] * len(p)
        slots += list(range(4, 4 + len(p)))
        pos.append(p)
        head.append(h)
    arenas, slots = np.array(arenas), np.array(slots)
    pos, head = np.concatenate(pos), np.concatenate(head)
    assert many.add_many(arenas, slots, pos, head)
    assert np.array_equal(many._rec, one._rec) and np.array_equal(many._occupied, one._occupied)
    before = many._rec.copy(), many._occupied.copy()
    free = np.array([10])
    at = many.positions(1)[:1]  # arena 1's robot 0
    far = np.array([[0.5 * ARENA[0], 0.5 * ARENA[1]]])
    for b, s, p in [(0, np.array([0]), far),  # occupied
                    (1, free, np.array([[0.0, 0.0]])),  # not inside
                    (2, free, many.positions(2)[:1] + [0.5 * P.radius, 0.0])]:  # a live robot
        assert not many.add_many(np.array([b]), s, p, np.zeros(1))
    two = np.array([[0.3, 0.25], [0.3 + P.radius, 0.25]])  # two new robots overlapping
    assert not many.add_many(np.array([1, 1]), np.array([10, 11]), two, np.zeros(2))
    assert np.array_equal(many._rec, before[0]) and np.array_equal(many._occupied, before[1])
    if np.all(np.linalg.norm(many.positions(0) - at, axis=1) >= 2 * P.radius):
        # on arena 1's robot, clear in arena 0: another arena's robot is no obstacle
        assert many.add_many(np.array([0]), free, at, np.zeros(1))
    many.remove_many(np.array([0, 2, 2]), np.array([1, 0, 5]))
    assert not many._occupied[[1, 2 * SLOTS, 2 * SLOTS + 5]].any()
    with pytest.raises(ValueError, match="slot 0 is empty"):
        many.remove_many(np.array([1, 2]), np.array([2, 0]))
    assert not many._occupied[SLOTS + 2]  # arena 1, before the faulty one, was removed


@pytest.mark.parametrize("actuation", ["unicycle", "holonomic"])
def test_drive_is_step_live_then_live_bitwise(actuation):
    """`DiscWorld.drive(motion)` (one compiled call for unicycle robots) gives bitwise what
    `step_live(drive_commands(motion))` then `live()` give, over crowded steps with contacts,
    a leave and a join, and with work arrays too small at first (grown mid-call)."""
    from curve_env.disc import Buffers
    from curve_env.robot import drive_commands

    rng = np.random.default_rng(11)
    kw = {"n_slots": SLOTS, "arena": ARENA, "actuation": actuation}
    fused, chain = DiscWorld(P, **kw), DiscWorld(P, **kw)
    fused._buffers = Buffers(SLOTS, pairs=1)  # short from the start: drive must grow them
    pos = clear_poses(rng, np.zeros((0, 2)), 20)
    head = rng.uniform(-np.pi, np.pi, len(pos))
    for w in (fused, chain):
        w.add(np.arange(len(pos)), pos, head)
    contacts = 0
    for k in range(80):
        if k == 30:
            for w in (fused, chain):
                w.remove([3, 7])
        if k == 50:
            free = np.setdiff1d(np.arange(SLOTS), chain.slots)[:2]
            new = clear_poses(rng, chain.live().position, 2)
            for w in (fused, chain):
                w.add(free[:len(new)], new, np.zeros(len(new)))
        motion = rng.uniform(-1.2, 1.2, (chain.slots.size, 2))
        got = fused.drive(motion)
        chain.step_live(drive_commands(motion, P, actuation))
        want = chain.live()
        for field in ("slots", "position", "heading", "velocity", "angular_velocity",
                      "robot_contacts", "wall_contacts"):
            np.testing.assert_array_equal(getattr(got, field), getattr(want, field), err_msg=field)
        contacts += int(want.robot_contacts.sum())
    assert contacts > 0  # the robots did touch
    assert fused._buffers.near.shape[0] > 1  # and the short arrays were grown
    bad = np.zeros((fused.slots.size, 2))
    bad[2, 0] = np.nan
    with pytest.raises(ValueError, match=f"slot {int(fused.slots[2])}: non-finite"):
        fused.drive(bad)
    for world in (fused, World(P, n_slots=SLOTS, arena=ARENA, actuation=actuation)):
        with pytest.raises(ValueError, match="motion must have shape"):
            world.drive(np.zeros((world.slots.size, 3)))
