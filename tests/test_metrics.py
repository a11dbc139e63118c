"""Metrics: known values on a synthetic episode, and a real short episode with a zero policy."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from curve_env import curves
from curve_env.comms import Attempt, Counters
from curve_env.config import EnvConfig
from curve_env.env import CurveTrackingEnv, StepRecord
from curve_env.metrics import EpisodeRecorder, compute, min_centre_distance

KEYS = {
    "curve_distance_mean", "curve_distance_max", "spacing_min_ratio", "speed_mean", "speed_cv",
    "speed_error", "contacts", "wall_contacts", "min_separation", "admitted", "refused",
    "messages_total", "messages_per_admission_max", "return_mean", "reward_terms",
}
DT = 0.05
STEPS = 200  # 10 s
SETTLE = 4.0  # robots admitted from the start count from 4 s; robot 2 (admitted at 5 s) from 7 s
VD = 0.08


def _synthetic():
    """A fake env and a recorder fed with hand-made StepRecords of four robots on a circle.

    Robots 0 and 1 are admitted from the start, robot 2 from t = 5 s, robot 3 never.
    """
    circle = curves.make("circle")
    u_d = circle.length / 13
    env = SimpleNamespace(
        curves=(circle,), spacings=np.array([u_d]), capacities=np.array([13]),
        possible_agents=[f"robot_{i}" for i in range(4)], cfg=EnvConfig.from_kwargs(),
        message_counters=Counters(sent=17),
        admission_attempts=[Attempt(2, 0, 2, 90, 3, "admitted"), Attempt(3, 0, 3, 100, 5, "refused"),
                            Attempt(3, 0, 3, 120, 9, "abandoned")],
        record=None,
    )
    rec = EpisodeRecorder()
    for k in range(STEPS + 1):
        t = k * DT
        settled01 = t >= SETTLE
        adm2 = t >= 5.0
        settled2 = t >= 7.0
        u = np.array([0.0, circle.length / 3, 2 * circle.length / 3]) + VD * t
        pos = np.vstack([circle.point(u), [[0.2, 0.2]]])
        if k == 10:
            pos[1] = pos[0] + (0.08, 0.0)  # the closest approach of the episode
        dist = np.array([0.002 if settled01 else 0.3, -0.004 if settled01 else -0.2,
                         (0.001 if settled2 else 0.05) if adm2 else 0.5, 0.6])
        speed = np.array([0.09, 0.07, 0.08 if settled2 else 0.0, 0.0])
        gap = np.full((4, 2), 0.3)
        gap[0] = (0.2, 0.3) if settled01 else (0.05, 0.05)  # the early small gap must not count
        contacts = np.zeros(4, dtype=np.int64)
        if k in (20, 21, 150):
            contacts[:2] = 1
        walls = np.zeros(4, dtype=np.int64)
        if k in (30, 31):
            walls[2] = 1
        reward = np.full(4, -5.0 if k == 0 else -0.1)  # the reset observation's reward is ignored
        env.record = StepRecord(
            time=t, slots=np.arange(4), position=pos, heading=np.zeros(4),
            velocity=np.zeros((4, 2)), target=np.zeros(4, dtype=np.int64),
            assigned=np.array([0, 0, 0 if adm2 else -1, -1]), u=np.append(u, 0.0),
            distance=dist, along_speed=speed, desired_speed=np.full(4, VD), ring_gap=gap,
            has_ring=np.array([True, True, adm2, True]), robot_contacts=contacts,
            wall_contacts=walls, reward=reward,
            terms={"distance": np.full(4, -0.05), "speed": np.zeros(4)},
            links=np.zeros((0, 3), dtype=np.int64),
        )
        rec.record(env, None if k == 0 else {f"robot_{i}": -0.1 for i in range(4)})
    return rec, env


def test_synthetic_episode_gives_known_metrics():
    rec, env = _synthetic()
    m = compute(rec, env, settle=SETTLE)
    n01 = STEPS - round(SETTLE / DT) + 1  # steps with t >= 4 s
    n2 = STEPS - round(7.0 / DT) + 1
    total = 2 * n01 + n2
    assert m["settled_robot_steps"] == total
    assert m["curve_distance_mean"] == pytest.approx((n01 * 0.006 + n2 * 0.001) / total)
    assert m["curve_distance_max"] == pytest.approx(0.004)
    assert m["spacing_min_ratio"] == pytest.approx(0.2 / env.spacings[0])
    speeds = np.r_[np.full(n01, 0.09), np.full(n01, 0.07), np.full(n2, 0.08)]
    assert m["speed_mean"] == pytest.approx(speeds.mean())
    assert m["speed_cv"] == pytest.approx(speeds.std() / speeds.mean())
    assert m["speed_error"] == pytest.approx(np.mean(np.abs(speeds - VD) / VD))
    assert m["contacts"] == 3
    assert m["wall_contacts"] == 2
    assert m["min_separation"] == pytest.approx(0.08)
    assert m["min_clearance"] == pytest.approx(0.08 - 0.07)
    assert m["admitted"] == {"circle": 3}
    assert m["refused"] == 1
    assert m["refusals"] == {"circle": 1}
    assert m["messages_total"] == 17
    assert m["messages_per_admission_max"] == 5
    assert m["messages_per_admission_ratio_max"] == pytest.approx(5 / 6)
    assert m["admission_outcomes"] == {"abandoned": 1, "admitted": 1, "refused": 1}
    assert m["return_mean"] == pytest.approx(-0.1 * STEPS)
    assert m["reward_terms"] == {"distance": pytest.approx(-0.05 * STEPS), "speed": 0.0}
    assert (m["robots"], m["steps"], m["seconds"]) == (4, STEPS, pytest.approx(STEPS * DT))
    assert m["capacity"] == {"circle": 13}


def test_admitted_for_overrides_half_settle():
    rec, env = _synthetic()
    # robot 2 counts from 5 s + 0.5 s: its 0.05 m approach at 5.5 s .. 7 s is now in the max
    assert compute(rec, env, settle=SETTLE, admitted_for=0.5)["curve_distance_max"] == 0.05


def test_undefined_quantities_are_none_not_nan():
    rec, env = _synthetic()
    m = compute(rec, env, settle=100.0)
    for key in ("curve_distance_mean", "curve_distance_max", "spacing_min_ratio", "speed_mean",
                "speed_cv", "speed_error"):
        assert m[key] is None
    json.dumps(m, allow_nan=False)


def test_bad_settle_and_time_going_back():
    rec, env = _synthetic()
    with pytest.raises(ValueError, match="settle"):
        compute(rec, env, settle=-1.0)
    with pytest.raises(ValueError, match="earlier"):
        env.record = StepRecord(**{**env.record.__dict__, "time": 1.0})
        rec.record(env)
    with pytest.raises(ValueError, match="nothing recorded"):
        EpisodeRecorder().rows()


def test_min_centre_distance_matches_brute_force():
    rng = np.random.default_rng(3)
    p = rng.uniform(0, 2, size=(50, 2))
    d = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1))
    assert min_centre_distance(p) == pytest.approx(d[~np.eye(50, dtype=bool)].min())
    assert min_centre_distance(p[:1]) == math.inf


def _no_nan(value):
    if isinstance(value, dict):
        return all(_no_nan(v) for v in value.values())
    return not (isinstance(value, float) and not math.isfinite(value))


def test_real_episode_with_zero_policy():
    env = CurveTrackingEnv(curves=["circle", "ellipse"], n_robots=5, max_cycles=60,
                           schedule=[{"t": 1.0, "add": 1}, {"t": 2.0, "remove": 1}])
    rec = EpisodeRecorder()
    env.reset(seed=1)
    rec.record(env)
    while env.agents:
        _, rewards, *_ = env.step({a: env.encode_action([0.0, 0.0]) for a in env.agents})
        rec.record(env, rewards)
    m = compute(rec, env, settle=1.0)
    assert KEYS <= set(m)
    assert _no_nan(m)
    json.dumps(m, allow_nan=False)
    assert m["admitted"] == {"circle": 0, "ellipse": 0}
    assert m["refused"] == 5 and m["robots"] == 6
    assert m["curve_distance_mean"] is None and m["messages_per_admission_max"] is None
    assert isinstance(m["contacts"], int) and isinstance(m["min_separation"], float)
    assert m["steps"] == 60 and m["seconds"] == pytest.approx(3.0)
    assert set(m["reward_terms"]) == {"distance", "approach", "spacing", "speed", "collision",
                                      "message"}
    assert m["return_mean"] < 0
