"""Hostile input to the env API and EnvConfig: property-based (Hypothesis) and targeted tests.

Every bad input ends in a ValueError naming the parameter; every accepted config runs with
joins and leaves, robots inside the arena, overlap within the physics tests' bounds, and
finite rewards and observations; misuse never leaves the env broken.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import curve_env
from curve_env import config as C
from tests.test_physics import OVERLAP_TOL, WALL_TOL

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def check_invariants(env, obs: dict, rew: dict | None) -> None:
    """No robot outside the arena (beyond WALL_TOL), robot overlap <= OVERLAP_TOL, finite
    observations and rewards."""
    pos = env._world.live().position
    r = env.cfg.robot.radius
    w, h = env.cfg.arena
    assert np.isfinite(pos).all()
    if pos.size:
        assert pos.min() >= r - WALL_TOL and (pos[:, 0] <= w - r + WALL_TOL).all() \
            and (pos[:, 1] <= h - r + WALL_TOL).all(), pos
    if len(pos) > 1:
        d = np.hypot(*(pos[:, None, :] - pos[None, :, :]).transpose(2, 0, 1))
        d[np.diag_indices(len(pos))] = np.inf
        assert 2 * r - d.min() <= OVERLAP_TOL, 2 * r - d.min()
    for o in obs.values():
        assert np.isfinite(o).all()
    for x in (rew or {}).values():
        assert math.isfinite(x)


# ----------------------------------------------------------------- config strategies

NAMES = [f"robot_{i}" for i in range(14)] + ["robot_01", "bob", "robot_-1"]


def sometimes(draw, good, bad):
    """`good` drawn 7 times in 8, a hostile value from `bad` otherwise."""
    return draw(bad) if draw(st.integers(0, 7)) == 7 else draw(good)


@st.composite
def event_dicts(draw) -> dict:
    e = {"t": sometimes(draw, st.floats(0.0, 1.0), st.sampled_from([-1.0, math.inf, 10**400]))}
    if draw(st.booleans()):
        e["add"] = sometimes(draw, st.integers(0, 3), st.sampled_from([-1, 10**400, 1.5]))
    if draw(st.booleans()):
        e["remove"] = draw(st.one_of(st.integers(0, 2), st.lists(st.sampled_from(NAMES),
                                                                  max_size=2)))
    return e


@st.composite
def configs(draw) -> dict:
    """Mostly plausible configs with schedules, about one value in eight out of range or of the
    wrong type (so either construction raises ValueError or the config runs); substeps mostly
    at or just above the fewest the physics bounds accept."""
    actuation = draw(st.sampled_from(["unicycle", "holonomic"]))
    control_dt = draw(st.sampled_from([0.02, 0.05, 0.1]))
    if actuation == "holonomic":
        robot = {"holonomic_max_speed": draw(st.floats(0.05, 10.0)),
                 "max_accel": draw(st.floats(0.1, 1000.0))}
        params = C.RobotParams(**robot)
        top = params.holonomic_max_speed
        need = max(top * control_dt / C.MAX_SUBSTEP_TRAVEL, params.max_accel * control_dt / top)
    else:
        robot = {"max_wheel_speed": draw(st.floats(1.0, 100.0))}
        need = C.RobotParams(**robot).max_speed * control_dt / C.MAX_SUBSTEP_TRAVEL
    fewest = max(1, math.ceil(need - 1e-9))
    cfg = {
        "curves": "circle",
        "actuation": actuation,
        "robot": robot,
        "control_dt": control_dt,
        "desired_speed": 0.02,
        "n_robots": sometimes(draw, st.integers(0, 10), st.sampled_from([-1, 10**400, 2.0])),
        "max_cycles": draw(st.integers(1, 25)),
        "schedule": sorted(draw(st.lists(event_dicts(), max_size=4)),
                           key=lambda e: e["t"] if isinstance(e["t"], float) else 0.0),
        "substeps": sometimes(draw, st.integers(fewest, fewest + 3),
                              st.sampled_from([0, fewest - 1, 10**9])),
        "arena": sometimes(draw, st.sampled_from([(2.0, 1.5), (1.8, 1.4), (2.5, 2.0)]),
                           st.sampled_from([(2.0, 10**400), (0.05, 1.0)])),
        "reward": {"collision": sometimes(draw, st.sampled_from([1.0, 1e6]),
                                          st.sampled_from([1e7, 1e308])),
                   "speed": draw(st.floats(0.0, 1e6))},
    }
    if draw(st.booleans()):
        cfg["max_robots"] = sometimes(draw, st.integers(22, 30), st.integers(1, 3))
    for key, high, bound in (("n_neighbours", 8, C.MAX_NEIGHBOURS), ("n_inbox", 8, C.MAX_INBOX),
                             ("max_curves", 6, C.MAX_CURVES)):
        if draw(st.booleans()):
            cfg[key] = sometimes(draw, st.integers(1, high), st.sampled_from([0, bound + 1]))
    if draw(st.booleans()):
        cfg["preview_distances"] = sometimes(
            draw, st.lists(st.floats(0.001, 5.0), min_size=1, max_size=6),
            st.sampled_from([[], [0.1] * (C.MAX_PREVIEW + 1), [10**400]]))
    return cfg


def run_episode(env, seed: int) -> None:
    """Random actions with random add_robots / remove_robots calls; only ValueError may come
    from those calls, and the env keeps working after one."""
    obs, _ = env.reset(seed=seed)
    check_invariants(env, obs, None)
    rng = np.random.default_rng(seed)
    while env.agents or not env._ended:
        if rng.random() < 0.2:
            try:
                env.add_robots(int(rng.integers(0, 3)))
            except ValueError:
                pass
        if env.agents and rng.random() < 0.2:
            try:
                env.remove_robots([env.agents[int(rng.integers(len(env.agents)))]])
            except ValueError:
                pass
        acting = [a for a in env.agents if env._slot_of[a] not in env._pending_leave]
        acts = {a: rng.uniform(-1.2, 1.2, 9).astype(np.float32) for a in acting}
        obs, rew, term, trunc, _ = env.step(acts)
        check_invariants(env, obs, rew)
        if all(trunc.values()) and trunc:
            break
    assert env._ended
    with pytest.raises(ValueError, match="reset"):
        env.step({})
    with pytest.raises(ValueError, match="reset"):
        env.add_robots(1)


@SETTINGS
@given(cfg=configs(), seed=st.integers(0, 2**32))
def test_random_configs_either_raise_value_error_or_run(cfg, seed):
    try:
        env = curve_env.parallel_env(**cfg)
    except ValueError as err:
        event(f"rejected: {str(err).split()[0]}")
        return
    event("accepted")
    run_episode(env, seed)


@settings(max_examples=25, deadline=None, derandomize=True)
@given(n=st.integers(0, 8), events=st.lists(
    st.tuples(st.floats(0.0, 0.6), st.integers(0, 3),
              st.one_of(st.integers(0, 3), st.lists(st.integers(0, 13), max_size=2))),
    max_size=5), seed=st.integers(0, 1000))
def test_schedules_validated_as_a_whole_never_fail_mid_episode(n, events, seed):
    """Schedules mixing joins, random and named removals: accepted ones run on every seed."""
    schedule = [{"t": t, "add": a, "remove": [f"robot_{i}" for i in r] if isinstance(r, list)
                 else r} for t, a, r in sorted(events, key=lambda e: e[0])]
    try:
        env = curve_env.parallel_env(curves="circle", n_robots=n, schedule=schedule,
                                     max_cycles=14)
    except ValueError as err:
        assert "schedule" in str(err) or "n_robots" in str(err), str(err)
        event("rejected")
        return
    event("accepted")
    for s in (seed, seed + 1):
        run_episode(env, s)


EXTREMES = [0.0, -0.0, 1.0, -1.0, 1e-45, -1e-45, 3.4e38, -3.4e38, 1e30, -1e30, 0.5, -0.5]


@settings(max_examples=40, deadline=None, derandomize=True)
@given(rows=st.lists(st.lists(st.one_of(st.sampled_from(EXTREMES),
                                        st.floats(width=32, allow_nan=False, allow_infinity=False)),
                              min_size=9, max_size=9), min_size=1, max_size=8))
def test_random_message_actions_never_raise_and_observations_stay_finite(rows):
    env = curve_env.parallel_env(curves=["circle", "ellipse"], n_robots=5, max_cycles=6,
                                 comm_radius=1.0, sensing_radius=1.0)
    env.reset(seed=0)
    k = 0
    while env.agents:
        acts = {a: np.asarray(rows[(k + i) % len(rows)], dtype=np.float32)
                for i, a in enumerate(env.agents)}
        obs, rew, *_ = env.step(acts)
        check_invariants(env, obs, rew)
        k += 1


# ----------------------------------------------------------------- physics at the bounds

@pytest.mark.parametrize("actuation, robot", [
    ("holonomic", {"holonomic_max_speed": 10.0, "max_accel": 1000.0}),
    ("holonomic", {"holonomic_max_speed": 0.5, "max_accel": 160.0}),
    ("unicycle", {}),
])
def test_robots_stay_inside_at_the_substep_bounds(actuation, robot):
    """The fewest substeps the config accepts, robots driven into the corners and each other at
    full speed: inside the arena and overlap within the physics tests' bounds."""
    params = C.RobotParams(**robot)
    top = params.holonomic_max_speed if actuation == "holonomic" else params.max_speed
    sub = math.ceil(top * 0.05 / C.MAX_SUBSTEP_TRAVEL - 1e-9)
    if actuation == "holonomic":
        sub = max(sub, math.ceil(params.max_accel * 0.05 / top - 1e-9))
    cfg = dict(curves="circle", n_robots=30, actuation=actuation, robot=robot, max_cycles=160,
               desired_speed=0.01)
    with pytest.raises(ValueError, match="substeps"):
        curve_env.parallel_env(**cfg, substeps=sub - 1)
    env = curve_env.parallel_env(**cfg, substeps=sub)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(3)
    corners = np.array([[0.0, 0.0], [2.0, 1.5], [2.0, 0.0], [0.0, 1.5]])
    k = 0
    while env.agents:
        pos = env._world.live().position
        d = corners[(k // 40) % 4] - pos
        acts = {}
        for j, a in enumerate(env.agents):
            x = rng.uniform(-1, 1, 9).astype(np.float32)
            if actuation == "holonomic":
                x[:2] = d[j] / np.linalg.norm(d[j])
            else:
                x[:2] = rng.choice([-1.0, 1.0], size=2)
            acts[a] = x
        obs, rew, *_ = env.step(acts)
        check_invariants(env, obs, rew)
        k += 1


def test_holonomic_drive_bound_is_enforced():
    with pytest.raises(ValueError, match="max_accel"):
        curve_env.parallel_env(actuation="holonomic", robot={"max_accel": 1000.0})


# ----------------------------------------------------------------- targeted

HUGE = 10**400


@pytest.mark.parametrize("kw, word", [
    ({"n_robots": HUGE}, "n_robots"),
    ({"max_robots": 10**12}, "max_robots"),
    ({"max_cycles": 10**30}, "max_cycles"),
    ({"substeps": 10**9}, "substeps"),
    ({"n_neighbours": 10**9}, "n_neighbours"),
    ({"n_inbox": 10**9}, "n_inbox"),
    ({"max_curves": 10**9}, "max_curves"),
    ({"curve_resolution": HUGE}, "curve_resolution"),
    ({"preview_distances": [0.1] * 1000}, "preview_distances"),
    ({"preview_distances": [HUGE]}, "preview_distances"),
    ({"arena": [HUGE, 1.5]}, "arena"),
    ({"arena": None}, "arena"),
    ({"arena": [0.08, 1.5]}, "arena"),
    ({"spacing": HUGE}, "spacing"),
    ({"spacing": 0.01}, "spacing"),
    ({"control_dt": HUGE}, "control_dt"),
    ({"reward": {"distance": HUGE}}, "reward.distance"),
    ({"reward": {"collision": 1e308}}, "reward.collision"),
    ({"robot": {"radius": HUGE}}, "radius"),
    ({"robot": {"mass": 1e-300}}, "mass"),
    ({"robot": {"max_wheel_speed": 1e-300}}, "max_wheel_speed"),
    ({"schedule": 5}, "schedule"),
    ({"schedule": [{"t": 1, "add": HUGE}]}, "schedule[0].add"),
    ({"schedule": [{"t": 1, "remove": HUGE}]}, "schedule[0].remove"),
    ({"schedule": [{"t": HUGE, "add": 1}]}, "schedule[0].t"),
    ({"schedule": [{"t": 1, "add": 1}] * (C.MAX_SCHEDULE_EVENTS + 1)}, "schedule"),
    ({"schedule": [{"t": 1, "add": 1000}]}, "schedule[0]"),
    ({"schedule": [{"t": 1, "remove": ["robot_0", "robot_0"]}]}, "schedule[0]"),
    ({"schedule": [{"t": 1, "remove": ["robot_0"]}, {"t": 2, "remove": ["robot_0"]}]},
     "schedule[1]"),
    ({"schedule": [{"t": 1, "remove": ["robot_6"]}], "max_robots": 8}, "schedule[0]"),
    ({"schedule": [{"t": 1, "remove": ["robot_99"]}]}, "possible_agents"),
    ({"schedule": [{"t": 1, "remove": 5}, {"t": 2, "remove": ["robot_0", "robot_1"]}]},
     "schedule[0].remove"),
    ({"schedule": [{"t": 1, "remove": 7}]}, "schedule[0].remove"),
    ({"substeps": 1}, "substeps"),
])
def test_hostile_config_values_raise_value_error_naming_them(kw, word):
    with pytest.raises(ValueError) as err:
        curve_env.parallel_env(**{"curves": "circle", **kw})
    assert word in str(err.value), str(err.value)
    assert len(str(err.value)) < 600


def test_many_joins_error_names_the_schedule():
    with pytest.raises(ValueError, match=r"schedule\[0\] \(t=1 s\) brings 1006 robots"):
        curve_env.parallel_env(schedule=[{"t": 1, "add": 1000}])
    with pytest.raises(ValueError, match="n_robots brings 400"):
        curve_env.parallel_env(n_robots=400)


@pytest.mark.parametrize("seed", [-1, 1.5, "1", True, [1]])
def test_bad_seeds_raise_value_error(seed):
    env = curve_env.parallel_env(n_robots=2)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=seed)
    with pytest.raises(ValueError, match="seed"):
        curve_env.env(n_robots=2).reset(seed=seed)
    env.reset(seed=np.int64(3))  # numpy integers are seeds too
    with pytest.raises(ValueError, match="options"):
        env.reset(options=5)


def test_properties_before_reset_are_empty():
    env = curve_env.parallel_env(n_robots=3)
    assert env.message_counters.sent == 0 and env.admission_attempts == []
    assert env.assigned == {} and env.record is None
    assert not env.state().any() and env.snapshot().position.shape == (0, 2)
    for call in (lambda: env.step({}), lambda: env.add_robots(1),
                 lambda: env.remove_robots(["robot_0"])):
        with pytest.raises(ValueError, match="reset"):
            call()


def test_remove_robots_beside_a_scheduled_random_removal():
    env = curve_env.parallel_env(n_robots=4, schedule=[{"t": 0.05, "remove": 4}], max_cycles=5)
    for seed in range(5):
        env.reset(seed=seed)
        env.remove_robots(["robot_0"])
        _, _, term, _, _ = env.step({a: np.zeros(9) for a in env.agents if a != "robot_0"})
        assert all(term.values()) and len(term) == 4 and env.agents == []
        for _ in range(4):
            env.step({})
        assert env._ended


def test_remove_robots_is_atomic_and_checks_its_argument():
    env = curve_env.parallel_env(n_robots=3, schedule=[{"t": 1.0, "remove": ["robot_2"]}])
    env.reset(seed=0)
    for bad, word in [("robot_0", "list"), (None, "list"), ([0], "unknown"),
                      (["robot_1", "robot_1"], "twice"), (["robot_0", "robot_9"], "unknown"),
                      (["robot_2"], "schedule")]:
        with pytest.raises(ValueError, match=word):
            env.remove_robots(bad)
        assert env._pending_leave == []
    env.step({a: np.zeros(9) for a in env.agents})


def test_api_misuse_after_the_end_is_a_value_error():
    env = curve_env.parallel_env(n_robots=2, max_robots=6, max_cycles=2)
    env.reset(seed=0)
    while env.agents:
        env.step({a: np.zeros(9) for a in env.agents})
    for call, word in [(lambda: env.add_robots(1), "add_robots"), (lambda: env.step({}), "step"),
                       (lambda: env.remove_robots(["robot_0"]), "remove_robots")]:
        with pytest.raises(ValueError, match=f"{word}.*ended.*reset"):
            call()
    obs, _ = env.reset(seed=0)
    assert len(obs) == 2 and env.add_robots(1).keys() == {"robot_2"}


def test_add_robots_keeps_the_schedules_names():
    """The schedule's joiners keep their names whatever add_robots does, and its named
    removal finds its robot."""
    env = curve_env.parallel_env(n_robots=2, max_robots=5, max_cycles=20,
                                 schedule=[{"t": 0.2, "add": 2}, {"t": 0.5, "remove": ["robot_3"]}])
    env.reset(seed=0)
    assert env.add_robots(1).keys() == {"robot_4"}
    with pytest.raises(ValueError, match="max_robots"):
        env.add_robots(1)
    seen = set()
    while env.agents:
        _, _, term, _, _ = env.step({a: np.zeros(9) for a in env.agents})
        seen |= {a for a, t in term.items() if t}
    assert seen == {"robot_3"}


def test_random_removals_spare_robots_named_later():
    schedule = [{"t": 0.05, "remove": 3}, {"t": 0.2, "remove": ["robot_1"]}]
    for seed in range(20):
        env = curve_env.parallel_env(n_robots=4, schedule=schedule, max_cycles=6)
        env.reset(seed=seed)
        _, _, term, _, _ = env.step({a: np.zeros(9) for a in env.agents})
        assert not term["robot_1"] and sum(term.values()) == 3
        while env.agents:
            env.step({a: np.zeros(9) for a in env.agents})


def test_checks_hold_under_python_O():
    code = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {os.getcwd()!r})
        import curve_env
        cases = [dict(n_robots=10**400), dict(substeps=10**9), dict(reward={{"speed": 1e308}}),
                 dict(schedule=[{{"t": 1, "remove": ["robot_0", "robot_0"]}}]),
                 dict(actuation="holonomic", substeps=4)]
        for kw in cases:
            try:
                curve_env.parallel_env(**kw)
                print("NO ERROR", kw)
            except ValueError:
                print("OK")
        env = curve_env.parallel_env(n_robots=2, max_cycles=1)
        for call in (lambda: env.reset(seed=-1), lambda: env.step({{}})):
            try:
                call()
                print("NO ERROR")
            except ValueError:
                print("OK")
        env.reset(seed=0)
        env.step({{a: [0.0] * 9 for a in env.agents}})
        try:
            env.add_robots(0)
            print("NO ERROR")
        except ValueError:
            print("OK")
        """
    )
    out = subprocess.run([sys.executable, "-O", "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["OK"] * 8, out.stdout


def test_a_joiner_without_a_clear_pose_waits_and_a_named_removal_cancels_it(monkeypatch):
    """Crowding is simulated by a pose search that finds nothing at the join's step: the
    joiners wait (no exception), join at the next step, and a named removal of one still
    waiting cancels its join."""
    env = curve_env.parallel_env(n_robots=2, max_cycles=10, schedule=[
        {"t": 0.05, "add": 2}, {"t": 0.1, "remove": ["robot_3"]}, {"t": 0.15, "add": 1}])
    env.reset(seed=0)
    find = env._find_poses
    crowded = {1, 2}  # steps at which no pose is found

    def search(k):
        return find(k)[:0] if env._cycle in crowded else find(k)

    monkeypatch.setattr(env, "_find_poses", search)
    obs, *_ = env.step({a: np.zeros(9) for a in env.agents})
    assert env.agents == ["robot_0", "robot_1"] and env._schedule.waiting == [2, 3]
    obs, _, term, _, _ = env.step({a: np.zeros(9) for a in env.agents})
    assert env._schedule.waiting == [2] and "robot_3" not in term  # never joined: no termination
    obs, *_ = env.step({a: np.zeros(9) for a in env.agents})
    assert env.agents == ["robot_0", "robot_1", "robot_2", "robot_4"] and env._schedule.waiting == []
    check_invariants(env, obs, None)
