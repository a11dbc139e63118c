"""Golden episodes: today's behaviour, replayed bitwise (`scripts/record_golden.py` records them).

Each scenario of `SCENARIOS` is run again from its pinned config and seed and compared step by
step, field by field, with `tests/data/golden/<scenario>.npz`: the same dtypes, shapes and
bytes (positions [m], headings [rad] and velocities [m/s] of the physics state, observations,
rewards, terminations, truncations, infos, the agent lists and the message counters). The first
difference fails the test with its scenario, step, field and largest difference.

The env gives no config key for the pymunk path (`World(pymunk_path=...)` is chosen inside
`reset`, "auto"), so only the path the probe picks is replayed here; tests/test_physics.py
checks the compiled and public paths against each other.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("record_golden",
                                               ROOT / "scripts" / "record_golden.py")
rg = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rg)

META = json.loads((rg.OUT_DIR / rg.SIDECAR).read_text())


def first_mismatch(expected: list[dict], actual: list[dict]) -> str | None:
    """Where two recorded episodes (`record_golden.unpack` form) first differ, or None if they
    are bitwise equal: the first step that differs and, for each of its fields that differs
    (in `FIELDS` order, the physics state first), the dtype, the shape or the largest
    difference and where it is."""
    for t in range(min(len(expected), len(actual))):
        found = [f"field {field!r}: {why}" for field in rg.FIELDS
                 if (why := _difference(expected[t][field], actual[t][field])) is not None]
        if found:
            return f"step {t}, " + "; ".join(found)
    if len(expected) != len(actual):
        return f"{len(actual) - 1} steps, expected {len(expected) - 1}"
    return None


def _difference(e: np.ndarray, a: np.ndarray) -> str | None:
    """How array `a` differs from `e` in dtype, shape or bytes; None if it does not."""
    if e.dtype != a.dtype:
        return f"dtype {a.dtype}, expected {e.dtype}"
    if e.shape != a.shape:
        return f"shape {a.shape}, expected {e.shape}"
    if e.tobytes() == a.tobytes():
        return None
    diff = np.abs(a.astype(np.float64) - e.astype(np.float64))
    diff[np.isnan(diff)] = np.inf  # NaN against a number (or another NaN's bits)
    where = np.unravel_index(np.argmax(diff), diff.shape)
    at = tuple(int(i) for i in where)
    return (f"max |diff| {diff.max():.3e} at {at} ({a[where].item()!r}, expected "
            f"{e[where].item()!r}; {int((diff > 0).sum())} elements differ)")


def stored(name: str) -> list[dict]:
    return rg.unpack(rg.load_npz(rg.OUT_DIR / f"{name}.npz"))


def test_the_sidecar_describes_the_recorded_scenarios():
    """The scenarios, field and key names the recorder has now are the ones the goldens were
    recorded with (editing a scenario needs a re-recording)."""
    assert META["fields"] == list(rg.FIELDS)
    assert META["counter_keys"] == list(rg.COUNTER_KEYS)
    assert META["info_keys"] == list(rg.INFO_KEYS)
    assert sorted(META["scenarios"]) == sorted(rg.SCENARIOS)
    for name, scenario in rg.SCENARIOS.items():
        rg.check_pinned(name, scenario)
        recorded = dict(META["scenarios"][name])
        assert recorded.pop("steps") == scenario["config"]["max_cycles"]
        assert recorded == rg.jsonable(scenario), f"scenario {name!r} changed since recording"


@pytest.mark.parametrize("name", sorted(rg.SCENARIOS))
def test_golden_episode_replays_bitwise(name):
    expected = stored(name)
    actual = rg.run_episode(rg.SCENARIOS[name])
    where = first_mismatch(expected, actual)
    now = rg.versions()
    assert where is None, (
        f"golden {name!r} differs at {where}; recorded with {META['versions']}, replayed with "
        f"{now}. Re-record (python scripts/record_golden.py) only for an intended change.")


def test_the_comparison_catches_one_ulp_and_one_row():
    """first_mismatch finds a one-ulp change of any float field, a flipped flag and a missing
    row, at the step where it is, and nothing in an unchanged copy."""
    golden = stored("join_leave")

    def copy() -> list[dict]:
        return [{f: a.copy() for f, a in step.items()} for step in golden]

    assert first_mismatch(golden, copy()) is None
    for field, t in (("obs", 57), ("position", 3), ("heading", 150), ("reward", 299),
                     ("info", 0)):
        changed = copy()
        arr = changed[t][field].reshape(-1)
        arr[-1] = np.nextafter(arr[-1], np.inf)
        msg = first_mismatch(golden, changed)
        assert msg is not None and msg.startswith(f"step {t}, field {field!r}: max |diff|"), msg
        assert float(msg.split("max |diff| ")[1].split()[0]) > 0.0
    changed = copy()
    changed[120]["terminated"][0] ^= True
    assert first_mismatch(golden, changed).startswith("step 120, field 'terminated'")
    changed = copy()
    changed[80]["agents"] = changed[80]["agents"][:-1]
    assert first_mismatch(golden, changed).startswith("step 80, field 'agents': shape")
    assert first_mismatch(golden, copy()[:-1]) == "299 steps, expected 300"


def test_the_goldens_hold_what_they_are_for():
    """Each golden exercises what its scenario is for (so a replay compares something)."""
    keys = rg.COUNTER_KEYS
    final = {name: dict(zip(keys, stored(name)[-1]["counters"][0].tolist()))
             for name in rg.SCENARIOS}
    assigned, dist = rg.INFO_KEYS.index("assigned"), rg.INFO_KEYS.index("distance")

    start = stored("circle_admission")[0]["info"]
    tolerance = rg.SCENARIOS["circle_admission"]["config"]["claim_tolerance"]
    assert (start[:, assigned] == -1).all() and (np.abs(start[:, dist]) > tolerance).all()
    c = final["circle_admission"]
    assert c["outcomes.admitted"] > 0 and c["by_type.request"] > 0 and c["by_type.reply"] > 0

    steps = stored("join_leave")
    counts = [len(s["agents"]) for s in steps[:-1]]
    assert min(counts) < 4 < max(counts), counts
    assert sum(s["terminated"].sum() for s in steps) == 4  # two random, two named leavers
    assert final["join_leave"]["outcomes.admitted"] > 0

    c = final["two_curves_refused"]
    assert c["outcomes.refused"] > 0 and c["referee_overrides"] > 0 and c["by_type.ring"] > 0
    end = stored("two_curves_refused")[-1]["info"][:, assigned]
    assert np.bincount(end[end >= 0].astype(int)).tolist() == [3, 3] and (end < 0).sum() == 2

    steps = stored("holonomic")
    assert all((s["heading"] == 0.0).all() for s in steps)  # point masses never turn
    assert final["holonomic"]["outcomes.admitted"] > 0

    info = np.concatenate([s["info"] for s in stored("random_contacts")])
    assert info[:, rg.INFO_KEYS.index("robot_contacts")].sum() > 0
    assert info[:, rg.INFO_KEYS.index("wall_contacts")].sum() > 0
    c = final["random_contacts"]
    assert c["lost"] > 0 and c["malformed"] > 0
