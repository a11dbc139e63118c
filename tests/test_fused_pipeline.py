"""The pipeline's fused phases after the bus (`curve_env.fused`, one curve with the task's own
observation and reward) against its general path, phase by phase: bitwise the same steps."""

from __future__ import annotations

import numpy as np
import pytest

from curve_env.batched_env import BatchedCurveEnv
from curve_env.env import CurveTrackingEnv
from curve_env.scenario import CurveTask


class GeneralRows(CurveTask):
    """Test oracle: `CurveTask` with the pipeline's fused call refused, so every step takes
    the general path (`observe`, `reward` one phase at a time)."""

    def builtin_rows(self):
        return None


IMPLICIT = {"type": "implicit", "expression": "(x - 1)**2 + (y - 0.75)**2 - 0.09"}
CONFIGS = {
    "circle_disc": {"curves": "circle", "n_robots": 10, "physics": "disc"},
    "profiled_normalized": {"curves": "station_loop", "n_robots": 4, "obs_mode": "normalized",
                            "desired_speed": 0.06},
    "implicit_holonomic": {"curves": [IMPLICIT], "n_robots": 5, "actuation": "holonomic",
                           "physics": "disc", "infos": "light"},
    "schedule": {"curves": "ellipse", "n_robots": 4, "physics": "disc",
                 "schedule": [{"t": 0.5, "add": 2}, {"t": 1.0, "remove": 1},
                              {"t": 1.5, "add": 1, "remove": 2}]},
}


def _same(a, b) -> None:
    """Bitwise the same dicts of arrays, floats, bools and info dicts."""
    assert list(a) == list(b)
    for k in a:
        x, y = a[k], b[k]
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), k
        elif isinstance(x, dict):
            assert {n: type(v) for n, v in x.items()} == {n: type(v) for n, v in y.items()}, k
            assert x == y, k
        else:
            assert type(x) is type(y) and x == y, k


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_fused_steps_are_the_general_paths(name):
    """Random actions (messages and target choices included) through both paths, with joins,
    leaves, `add_robots` and `remove_robots` (robots without a projection hint among hinted
    ones), over two episodes: the same observations, rewards, flags, infos and records."""
    cfg = {**CONFIGS[name], "max_cycles": 40, "max_robots": 16}
    fast, oracle = CurveTrackingEnv(**cfg), CurveTrackingEnv(task=GeneralRows, **cfg)
    rng = np.random.default_rng(3)
    for seed in (1, 2):
        _same(fast.reset(seed=seed)[0], oracle.reset(seed=seed)[0])
        assert fast._pipe._builtin is not None and oracle._pipe._builtin is None
        for t in range(40):
            if t == 12:
                _same(fast.add_robots(2), oracle.add_robots(2))
            if t == 20:
                fast.remove_robots(fast.agents[1:2])
                oracle.remove_robots(oracle.agents[1:2])
            acts = {a: rng.uniform(-1, 1, 9).astype(np.float32) for a in fast.agents}
            got, want = fast.step(acts), oracle.step(dict(acts))
            for x, y in zip(got, want):
                _same(x, y)
            r, q = fast.record, oracle.record
            for field in ("target", "assigned", "u", "distance", "along_speed", "desired_speed",
                          "ring_gap", "has_ring", "reward", "links"):
                assert getattr(r, field).tobytes() == getattr(q, field).tobytes(), field
            if not fast.agents:
                break


def test_fused_batched_steps_are_the_general_paths():
    """The batched env (3 arenas, arenas' rows shifted on the bus) through both paths."""
    cfg = {"curves": "circle", "n_robots": 6, "max_cycles": 30,
           "schedule": [{"t": 0.5, "add": 1}, {"t": 1.0, "remove": 2}]}
    fast, oracle = BatchedCurveEnv(3, **cfg), BatchedCurveEnv(3, task=GeneralRows, **cfg)
    a, b = fast.reset(seed=5), oracle.reset(seed=5)
    assert a[0].tobytes() == b[0].tobytes()
    assert fast._pipe._builtin is not None and oracle._pipe._builtin is None
    rng = np.random.default_rng(4)
    for _ in range(35):
        acts = rng.uniform(-1, 1, (3, fast.n_slots, 9)).astype(np.float32)
        got, want = fast.step(acts), oracle.step(acts.copy())
        for x, y in zip(got[:4], want[:4]):
            assert x.tobytes() == y.tobytes()
        assert list(got[4]) == list(want[4])
        for k in got[4]:
            x, y = np.asarray(got[4][k]), np.asarray(want[4][k])
            assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), k


def test_tasks_with_their_own_rows_take_the_general_path():
    """A task overriding `observe` or `reward`, or several curves, is never fused."""

    class OwnObserve(CurveTask):
        def observe(self, inp):
            return super().observe(inp)

    class OwnReward(CurveTask):
        def reward(self, x):
            return super().reward(x)

    for kw in ({"task": OwnObserve}, {"task": OwnReward}, {"curves": ["circle", "ellipse"]}):
        env = CurveTrackingEnv(**kw)
        env.reset(seed=0)
        assert env._pipe._builtin is None, kw


def _quiet(rng, agents) -> dict:
    """Random actions without messages (message type NONE): the bus stays idle."""
    acts = {}
    for a in agents:
        x = rng.uniform(-1, 1, 9).astype(np.float32)
        x[3] = -1.0
        acts[a] = x
    return acts


@pytest.mark.parametrize("physics", ["disc", "pymunk"])
def test_idle_bus_steps_project_inside_the_fused_call(physics, monkeypatch):
    """Steps without messages project onto the curve inside `fused.after_bus` (the bus
    needs no distance then); with joins, leaves, `add_robots` and `remove_robots` (rows
    without a hint go the general projection's way) they match the general path bitwise."""
    from curve_env import fused

    tracked = []
    kernel = fused.after_bus

    def spy(track, *args):
        tracked.append(bool(track))
        return kernel(track, *args)

    monkeypatch.setattr(fused, "after_bus", spy)
    cfg = {"curves": "ellipse", "n_robots": 6, "physics": physics, "max_cycles": 40,
           "max_robots": 12, "schedule": [{"t": 0.5, "add": 2}, {"t": 1.0, "remove": 1}]}
    fast, oracle = CurveTrackingEnv(**cfg), CurveTrackingEnv(task=GeneralRows, **cfg)
    rng = np.random.default_rng(8)
    _same(fast.reset(seed=4)[0], oracle.reset(seed=4)[0])
    for t in range(40):
        if t == 15:
            _same(fast.add_robots(1), oracle.add_robots(1))
        if t == 25:
            fast.remove_robots(fast.agents[:1])
            oracle.remove_robots(oracle.agents[:1])
        acts = _quiet(rng, fast.agents)
        for x, y in zip(fast.step(acts), oracle.step(dict(acts))):
            _same(x, y)
        for field in ("u", "distance", "reward", "ring_gap"):
            assert getattr(fast.record, field).tobytes() == getattr(oracle.record, field).tobytes()
    # the first step (no hints yet) and the steps after joins project first, the rest inside
    assert sum(tracked) >= 30 and not all(tracked), tracked


def test_fused_projection_of_a_non_finite_hint_raises_naming_it():
    """A hint that is not finite (never made by the env itself) is named as the general
    projection names it, not computed on."""
    env = CurveTrackingEnv(curves="circle", n_robots=3, physics="disc")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    env.step(_quiet(rng, env.agents))
    env._pipe.hint[1, 0] = np.nan
    with pytest.raises(ValueError, match="hint"):
        env.step(_quiet(rng, env.agents))
