"""Tests of curve_env.robot and curve_env.physics: limits, invariants, no-slip, determinism."""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from curve_env import physics
from curve_env.physics import World, WorldState
from curve_env.robot import RobotParams, wheel_limit

P = RobotParams()
R = P.radius
ARENA = np.array([2.0, 1.5])
WALL_TOL = 0.002
"""allowed wall penetration [m]"""
OVERLAP_TOL = 0.005
"""allowed robot-robot overlap [m]"""
SLIP_TOL = 0.01
"""allowed lateral speed / speed"""


# ---------------------------------------------------------------------------- helpers


def grid_poses(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`n` robots on a jittered 10-column grid filling the arena, random headings."""
    cols = 10
    rows = -(-n // cols)
    xs, ys = np.meshgrid(np.linspace(0.15, 1.85, cols), np.linspace(0.15, 1.35, max(rows, 2)))
    pos = np.stack([xs.ravel(), ys.ravel()], 1)[:n]
    pos += rng.uniform(-0.01, 0.01, pos.shape)
    return np.arange(n), pos, rng.uniform(-np.pi, np.pi, n)


def wheel_commands(wheels: np.ndarray) -> np.ndarray:
    """(n, 2) wheel rim speeds as fractions of the limit -> (n, 2) unicycle (v, omega)."""
    vr, vl = wheels[:, 0] * P.max_speed, wheels[:, 1] * P.max_speed
    return np.stack([(vr + vl) / 2.0, (vr - vl) / P.axle_length], 1)


TARGETS = np.array([[1.0, 0.75], [0.0, 0.0], [2.0, 1.5], [2.0, 0.0], [0.0, 1.5], [1.0, 0.0]])


def stress_commands(state: WorldState, k: int, rng: np.random.Generator, actuation: str):
    """Commands at the robots' limits that pile the swarm into the centre, corners and walls.

    Every 300 steps the swarm seeks another point; 20% of the robots each step take random
    extreme commands instead (full wheel speeds forwards/backwards/opposite, or beyond the
    limits so that the World's own clipping is exercised).
    """
    n = state.alive.size
    d = TARGETS[(k // 300) % len(TARGETS)] - state.position
    noise = rng.random(n) < 0.2
    if actuation == "unicycle":
        bearing = np.angle(np.exp(1j * (np.arctan2(d[:, 1], d[:, 0]) - state.heading)))
        forward = np.where(np.cos(bearing) >= 0.0, 1.0, -1.0)
        cmd = np.stack([P.max_speed * forward, 8.0 * np.sin(bearing) * forward], 1)
        extremes = wheel_commands(rng.choice([-1.0, 0.0, 1.0], size=(noise.sum(), 2)))
        beyond = rng.uniform(-2.0, 2.0, (noise.sum(), 2)) * [P.max_speed, P.max_omega]
        cmd[noise] = np.where(rng.random((noise.sum(), 1)) < 0.5, extremes, beyond)
        v, omega = wheel_limit(cmd[:, 0], cmd[:, 1], P)
        cmd = np.where(rng.random((n, 1)) < 0.05, cmd, np.stack([v, omega], 1))
    else:
        cmd = d / np.linalg.norm(d, axis=1, keepdims=True) * P.max_accel
        cmd[noise] = rng.normal(size=(noise.sum(), 2)) * P.max_accel
    return cmd


def run_invariants(actuation: str, n: int, steps: int, seed: int) -> dict[str, float]:
    """Drive `n` robots for `steps` control steps, asserting the invariants after every step."""
    rng = np.random.default_rng(seed)
    world = World(P, n_slots=n, actuation=actuation)
    world.add(*grid_poses(n, rng))
    iu, ju = np.triu_indices(n, 1)
    worst = {"overlap": -np.inf, "wall": -np.inf, "speed": 0.0, "contacts": 0}
    state = world.state()
    for k in range(steps):
        world.step(stress_commands(state, k, rng, actuation))
        state = world.state()
        x = state.position
        assert np.all(np.isfinite(x)) and np.all(np.isfinite(state.velocity)), f"step {k}"
        assert np.all(np.isfinite(state.heading)) and np.all(np.isfinite(state.angular_velocity))
        wall = max(np.max(R - x), np.max(x - (ARENA - R)))
        overlap = 2.0 * R - np.min(np.linalg.norm(x[iu] - x[ju], axis=1))
        assert wall <= WALL_TOL, f"step {k}: wall penetration {wall * 1e3:.3f} mm"
        assert overlap <= OVERLAP_TOL, f"step {k}: robot overlap {overlap * 1e3:.3f} mm"
        worst["overlap"] = max(worst["overlap"], overlap)
        worst["wall"] = max(worst["wall"], wall)
        worst["speed"] = max(worst["speed"], float(np.max(np.linalg.norm(state.velocity, axis=1))))
        worst["contacts"] += int(state.robot_contacts.sum())
    world.close()
    return worst


def lateral_ratio(vec: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """|component of `vec` (n, 2) across `heading` (n,)| / |vec|."""
    lateral = -vec[:, 0] * np.sin(heading) + vec[:, 1] * np.cos(heading)
    return np.abs(lateral) / np.linalg.norm(vec, axis=1)


# ---------------------------------------------------------------------------- robot


def test_robot_params_defaults_and_derived_limits():
    assert (P.radius, P.mass, P.wheel_radius, P.axle_length) == (0.035, 0.15, 0.0205, 0.053)
    assert P.max_speed == pytest.approx(6.28 * 0.0205)
    assert P.max_speed == pytest.approx(0.1287, abs=1e-4)
    assert P.max_omega == pytest.approx(2.0 * P.max_speed / 0.053)
    assert (P.max_accel, P.holonomic_max_speed) == (2.0, 0.5)
    with pytest.raises(AttributeError):
        P.radius = 0.1  # frozen


@pytest.mark.parametrize("name", [
    "radius", "mass", "wheel_radius", "axle_length", "max_wheel_speed", "max_accel",
    "holonomic_max_speed",
])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf, -math.inf, "1", None, True])
def test_robot_params_rejects_bad_values(name, value):
    with pytest.raises(ValueError, match=name):
        RobotParams(**{name: value})


def test_wheel_limit_keeps_commands_within_limits():
    v = np.array([0.05, -0.1, 0.0, 0.0])
    omega = np.array([1.0, -0.5, 4.8, -4.8])
    lv, lo = wheel_limit(v, omega, P)
    np.testing.assert_array_equal(lv, v)
    np.testing.assert_array_equal(lo, omega)


def test_wheel_limit_scales_both_by_one_factor_to_the_limit():
    rng = np.random.default_rng(3)
    v = rng.uniform(-1.0, 1.0, 1000)
    omega = rng.uniform(-40.0, 40.0, 1000)
    beyond = np.abs(v) + np.abs(omega) * P.axle_length / 2.0 > P.max_speed
    v, omega = v[beyond], omega[beyond]
    lv, lo = wheel_limit(v, omega, P)
    fastest = np.abs(lv) + np.abs(lo) * P.axle_length / 2.0
    np.testing.assert_allclose(fastest, P.max_speed, rtol=1e-12)  # all were beyond
    np.testing.assert_allclose(lv * omega, lo * v, rtol=1e-12, atol=1e-15)  # ratio kept
    assert np.all(np.sign(lv) == np.sign(v)) and np.all(np.sign(lo) == np.sign(omega))
    # the wheel speeds themselves are within the limit
    half = P.axle_length / 2.0
    assert np.max(np.abs(lv + lo * half)) <= P.max_speed * (1 + 1e-12)
    assert np.max(np.abs(lv - lo * half)) <= P.max_speed * (1 + 1e-12)


def test_wheel_limit_broadcasts_and_accepts_scalars():
    lv, lo = wheel_limit(1.0, 0.0, P)
    assert float(lv) == pytest.approx(P.max_speed) and float(lo) == 0.0
    lv, lo = wheel_limit(np.zeros((3, 4)), 100.0, P)
    assert lv.shape == lo.shape == (3, 4)
    np.testing.assert_allclose(lo, P.max_omega)


# ---------------------------------------------------------------------------- construction


def test_physics_is_the_only_module_importing_pymunk():
    import pathlib
    import re

    package = pathlib.Path(physics.__file__).parent
    importers = sorted(
        str(f.relative_to(package)) for f in package.rglob("*.py")
        if re.search(r"^\s*(import|from)\s+pymunk", f.read_text(), re.MULTILINE)
    )
    assert importers == ["physics.py"]


def test_space_is_in_si_units_with_deterministic_solver_settings():
    world = World(P, n_slots=2)
    space = world._space
    assert space.collision_slop == physics.COLLISION_SLOP <= 0.001
    assert space.collision_bias == physics.COLLISION_BIAS == 0.0
    assert tuple(space.gravity) == (0.0, 0.0) and space.damping == 1.0
    assert space.iterations == physics.SOLVER_ITERATIONS
    assert world.dt == pytest.approx(0.05 / 16) and world.dt <= 0.004
    world.close()


@pytest.mark.parametrize("kwargs, name", [
    ({"n_slots": 0}, "n_slots"),
    ({"n_slots": 2.5}, "n_slots"),
    ({"n_slots": 2, "arena": (0.05, 1.5)}, "arena"),
    ({"n_slots": 2, "arena": (math.nan, 1.5)}, "arena"),
    ({"n_slots": 2, "arena": "big"}, "arena"),
    ({"n_slots": 2, "control_dt": 0.0}, "control_dt"),
    ({"n_slots": 2, "control_dt": math.nan}, "control_dt"),
    ({"n_slots": 2, "substeps": 0}, "substeps"),
    ({"n_slots": 2, "substeps": 2.0}, "substeps"),
    ({"n_slots": 2, "actuation": "tracked"}, "actuation"),
])
def test_world_rejects_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        World(P, **kwargs)


def test_world_rejects_bad_robot():
    with pytest.raises(ValueError, match="robot"):
        World({"radius": 0.035}, n_slots=2)


# ---------------------------------------------------------------------------- invariants


def test_invariants_unicycle_10k_steps_50_robots():
    """The issue's hard requirement: 10^4 control steps, 50 robots at their limits."""
    t0 = time.perf_counter()
    worst = run_invariants("unicycle", n=50, steps=10_000, seed=0)
    print(f"\nunicycle 10^4 x 50: max overlap {worst['overlap'] * 1e3:.3f} mm, max wall "
          f"penetration {worst['wall'] * 1e3:.3f} mm, max speed {worst['speed']:.4f} m/s, "
          f"{worst['contacts']} contact counts, {time.perf_counter() - t0:.1f} s")
    assert worst["contacts"] > 10_000  # the swarm really was jammed, not spread out


def test_invariants_holonomic_50_robots():
    t0 = time.perf_counter()
    worst = run_invariants("holonomic", n=50, steps=3_000, seed=1)
    print(f"\nholonomic 3000 x 50: max overlap {worst['overlap'] * 1e3:.3f} mm, max wall "
          f"penetration {worst['wall'] * 1e3:.3f} mm, max speed {worst['speed']:.4f} m/s, "
          f"{time.perf_counter() - t0:.1f} s")
    assert worst["contacts"] > 3_000


@pytest.mark.slow
@pytest.mark.parametrize("actuation, seed", [("unicycle", 10), ("holonomic", 11)])
def test_invariants_long_100_robots(actuation, seed):
    worst = run_invariants(actuation, n=100, steps=20_000, seed=seed)
    print(f"\n{actuation} 2x10^4 x 100: max overlap {worst['overlap'] * 1e3:.3f} mm, "
          f"max wall penetration {worst['wall'] * 1e3:.3f} mm")


# ---------------------------------------------------------------------------- motion


FREE_POSES = np.array([[0.6, 0.45], [1.4, 0.45], [0.6, 1.05], [1.4, 1.05]])
"""four robots 0.6 m apart and 0.45 m from the walls: free for the short runs below"""


def random_free_commands(rng: np.random.Generator, n: int) -> np.ndarray:
    """Wheel extremes (full reversal, spinning in place, ...) and random in-limit commands."""
    wheels = rng.choice([-1.0, -0.5, 0.0, 0.5, 1.0], size=(n, 2))
    rnd = rng.random(n) < 0.3
    wheels[rnd] = rng.uniform(-1.0, 1.0, (rnd.sum(), 2))
    return wheel_commands(wheels)


def test_no_slip_at_substep_resolution():
    """One World step per physics substep: check every substep's velocity and displacement."""
    rng = np.random.default_rng(5)
    n, sub = len(FREE_POSES), 16
    world = World(P, n_slots=n, control_dt=0.05 / sub, substeps=1)
    world.add(np.arange(n), FREE_POSES, rng.uniform(-np.pi, np.pi, n))
    worst_velocity = worst_displacement = 0.0
    prev = world.state()
    for k in range(60 * sub):
        if k % sub == 0:
            cmd = random_free_commands(rng, n)
        world.step(cmd)
        s = world.state()
        assert not s.robot_contacts.any() and not s.wall_contacts.any()
        speed = np.linalg.norm(s.velocity, axis=1)
        moving = speed > 1e-6
        if moving.any():
            ratio = lateral_ratio(s.velocity[moving], s.heading[moving])
            worst_velocity = max(worst_velocity, float(ratio.max()))
        disp = s.position - prev.position
        mid = prev.heading + 0.5 * np.angle(np.exp(1j * (s.heading - prev.heading)))
        moved = np.linalg.norm(disp, axis=1) > 1e-9
        if moved.any():
            worst_displacement = max(
                worst_displacement, float(lateral_ratio(disp[moved], mid[moved]).max()))
        prev = s
    print(f"\nsubstep lateral ratio: velocity {worst_velocity:.5f}, displacement "
          f"{worst_displacement:.2e}")
    assert worst_velocity < SLIP_TOL
    assert worst_displacement < SLIP_TOL


def test_no_slip_over_control_steps_with_defaults():
    """Default World: displacement per control step vs its mean heading, end-of-step velocity.

    Commands are held for 3 control steps; the displacement is checked in the steps that repeat
    the previous command (in the first substep after a change the robot still moves with the
    old command, so that step's chord is not an arc of one (v, omega)).
    """
    rng = np.random.default_rng(6)
    n = len(FREE_POSES)
    world = World(P, n_slots=n)
    world.add(np.arange(n), FREE_POSES, rng.uniform(-np.pi, np.pi, n))
    worst_velocity = worst_displacement = 0.0
    prev = world.state()
    for k in range(90):
        if k % 3 == 0:
            cmd = random_free_commands(rng, n)
        world.step(cmd)
        s = world.state()
        assert not s.robot_contacts.any() and not s.wall_contacts.any()
        moving = np.linalg.norm(s.velocity, axis=1) > 1e-6
        if moving.any():
            worst_velocity = max(
                worst_velocity, float(lateral_ratio(s.velocity[moving], s.heading[moving]).max()))
        disp = s.position - prev.position
        mid = prev.heading + 0.5 * np.angle(np.exp(1j * (s.heading - prev.heading)))
        moved = np.linalg.norm(disp, axis=1) > 1e-6
        if k % 3 and moved.any():
            worst_displacement = max(
                worst_displacement, float(lateral_ratio(disp[moved], mid[moved]).max()))
        prev = s
    print(f"\ncontrol-step lateral ratio: velocity {worst_velocity:.5f}, displacement "
          f"{worst_displacement:.2e}")
    assert worst_velocity < SLIP_TOL
    assert worst_displacement < SLIP_TOL


def test_unicycle_follows_a_circle():
    """Constant (v, omega) traces a circle of radius v / omega at speed v."""
    world = World(P, n_slots=1)
    world.add(np.array([0]), np.array([[1.0, 0.75]]), np.array([0.0]))
    v, omega = wheel_limit(0.08, 2.0, P)
    cmd = np.array([[v, omega]])
    world.step(cmd)  # the first substep still carries the previous (zero) command
    s0 = world.state()
    steps = 40
    for _ in range(steps):
        world.step(cmd)
    s = world.state()
    assert np.linalg.norm(s.velocity[0]) == pytest.approx(v, rel=1e-9)
    assert s.angular_velocity[0] == pytest.approx(omega, rel=1e-9)
    turned = np.angle(np.exp(1j * (s.heading[0] - s0.heading[0])))
    assert turned == pytest.approx(np.angle(np.exp(1j * omega * steps * 0.05)), abs=1e-9)
    chord = np.linalg.norm(s.position[0] - s0.position[0])
    assert chord == pytest.approx(2.0 * v / omega * abs(math.sin(omega * steps * 0.05 / 2)),
                                  rel=1e-4)


def test_spinning_in_place_does_not_move():
    world = World(P, n_slots=1)
    world.add(np.array([0]), np.array([[1.0, 0.75]]), np.array([0.3]))
    for _ in range(20):
        world.step(np.array([[0.0, P.max_omega]]))
    s = world.state()
    np.testing.assert_allclose(s.position[0], [1.0, 0.75], atol=1e-12)
    assert s.angular_velocity[0] == pytest.approx(P.max_omega)


def test_world_clips_commands_beyond_the_wheel_limits():
    world = World(P, n_slots=2)
    world.add(np.array([0, 1]), np.array([[0.5, 0.75], [1.5, 0.75]]), np.array([0.0, 0.0]))
    for _ in range(3):
        world.step(np.array([[10.0, 0.0], [0.0, -100.0]]))
    s = world.state()
    assert s.velocity[0, 0] == pytest.approx(P.max_speed)
    assert s.angular_velocity[1] == pytest.approx(-P.max_omega)


def test_holonomic_point_mass():
    """x'' = u from rest, heading constant, speed clamped at holonomic_max_speed."""
    world = World(P, n_slots=1, actuation="holonomic")
    world.add(np.array([0]), np.array([[0.3, 0.3]]), np.array([0.7]))
    a = np.array([1.2, 0.9])  # |a| = 1.5 m/s^2 < max_accel
    for _ in range(4):
        world.step(a[None, :])
    s = world.state()
    t = 4 * 0.05
    np.testing.assert_allclose(s.velocity[0], a * t, rtol=1e-9)
    # symplectic Euler over the substeps, positions lag one substep of velocity
    np.testing.assert_allclose(s.position[0], [0.3, 0.3] + 0.5 * a * t**2, rtol=0, atol=1e-3)
    assert s.heading[0] == pytest.approx(0.7, abs=1e-15) and s.angular_velocity[0] == 0.0
    for _ in range(12):
        world.step(np.array([[3.0, -4.0]]))  # beyond max_accel: clipped
    s = world.state()
    assert np.linalg.norm(s.velocity[0]) <= P.holonomic_max_speed * (1 + 1e-12)
    assert s.heading[0] == pytest.approx(0.7, abs=1e-15)


def test_holonomic_acceleration_is_clipped():
    world = World(P, n_slots=1, actuation="holonomic")
    world.add(np.array([0]), np.array([[1.0, 0.75]]), np.array([0.0]))
    world.step(np.array([[30.0, 40.0]]))
    s = world.state()
    np.testing.assert_allclose(s.velocity[0], np.array([0.6, 0.8]) * P.max_accel * 0.05,
                               rtol=1e-9)


def test_robot_pushes_another_and_neither_passes_through():
    world = World(P, n_slots=2)
    world.add(np.array([0, 1]), np.array([[0.5, 0.75], [0.5 + 2 * R + 0.02, 0.75]]),
              np.array([0.0, 0.0]))
    cmd = np.array([[P.max_speed, 0.0], [0.0, 0.0]])
    touched = 0
    for _ in range(100):
        world.step(cmd)
        s = world.state()
        gap = s.position[1, 0] - s.position[0, 0]
        assert gap >= 2 * R - OVERLAP_TOL
        touched += s.robot_contacts[0]
    assert touched > 50
    assert s.position[1, 0] > 0.5 + 2 * R + 0.02 + 0.3  # pushed along
    assert s.velocity[1, 0] > 0.5 * P.max_speed


def test_contact_counts():
    """Pairs count once per robot per control step; walls count per distinct wall."""
    world = World(P, n_slots=4)
    world.add(np.arange(4),
              np.array([[1.0, 0.75], [1.0 + 2 * R + 0.001, 0.75], [R + 0.001, R + 0.001],
                        [1.0, 1.2]]),
              np.array([0.0, np.pi, -3 * np.pi / 4, 0.0]))
    cmd = np.array([[0.1, 0.0], [0.1, 0.0], [0.1, 0.0], [0.0, 0.0]])
    world.step(cmd)
    s = world.state()
    np.testing.assert_array_equal(s.robot_contacts, [1, 1, 0, 0])
    np.testing.assert_array_equal(s.wall_contacts, [0, 0, 2, 0])
    world.step(np.zeros((4, 2)))
    world.step(np.array([[-0.1, 0.0], [-0.1, 0.0], [-0.1, 0.0], [0.0, 0.0]]))
    world.step(np.array([[-0.1, 0.0], [-0.1, 0.0], [-0.1, 0.0], [0.0, 0.0]]))
    s = world.state()
    np.testing.assert_array_equal(s.robot_contacts, [0, 0, 0, 0])
    np.testing.assert_array_equal(s.wall_contacts, [0, 0, 0, 0])


def test_heading_is_wrapped():
    world = World(P, n_slots=1)
    world.add(np.array([0]), np.array([[1.0, 0.75]]), np.array([3.0]))
    for _ in range(100):
        world.step(np.array([[0.0, P.max_omega]]))
        h = world.state().heading[0]
        assert -np.pi <= h < np.pi


# ---------------------------------------------------------------------------- slots and state


def test_add_and_remove_mid_run():
    rng = np.random.default_rng(7)
    world = World(P, n_slots=8)
    world.add(np.array([0, 2, 4]), np.array([[0.5, 0.5], [1.0, 0.5], [1.5, 0.5]]),
              np.zeros(3))
    cmd = np.tile([0.1, 0.5], (8, 1))
    for _ in range(10):
        world.step(cmd)
    s = world.state()
    np.testing.assert_array_equal(s.alive, [1, 0, 1, 0, 1, 0, 0, 0])
    before = s.position.copy()
    world.remove(np.array([2]))
    s = world.state()
    np.testing.assert_array_equal(s.alive, [1, 0, 0, 0, 1, 0, 0, 0])
    assert not s.position[2].any() and not s.velocity[2].any() and s.heading[2] == 0.0
    np.testing.assert_array_equal(s.position[[0, 4]], before[[0, 4]])
    world.add(np.array([7, 2]), np.array([[1.0, 1.0], [0.3, 1.2]]), np.array([1.0, -1.0]))
    s = world.state()
    np.testing.assert_array_equal(s.position[[7, 2]], [[1.0, 1.0], [0.3, 1.2]])
    np.testing.assert_array_equal(s.heading[[7, 2]], [1.0, -1.0])
    assert not s.velocity[[7, 2]].any()
    np.testing.assert_array_equal(s.position[[0, 4]], before[[0, 4]])
    for _ in range(10):
        world.step(cmd)
    s = world.state()
    assert s.alive.sum() == 4
    # every live robot moved as commanded (the slot-to-body mapping survived the changes)
    np.testing.assert_allclose(s.angular_velocity[s.alive], 0.5)
    np.testing.assert_allclose(np.linalg.norm(s.velocity[s.alive], axis=1), 0.1)
    world.remove(np.array([0, 2, 4, 7]))
    world.step(cmd)
    assert not world.state().alive.any()
    world.add(*grid_poses(8, rng))
    world.step(cmd)
    assert world.state().alive.all()


def test_state_arrays_are_fresh_copies():
    world = World(P, n_slots=2)
    world.add(np.array([0]), np.array([[1.0, 0.75]]), np.array([0.0]))
    world.step(np.array([[0.1, 0.0], [0.0, 0.0]]))
    s = world.state()
    kept = {k: v.copy() for k, v in vars(s).items()}
    for v in vars(s).values():
        v[...] = 0
    s2 = world.state()
    for k, v in kept.items():
        np.testing.assert_array_equal(getattr(s2, k), v)
    world.step(np.array([[0.1, 0.0], [0.0, 0.0]]))
    assert s.position[0, 0] == 0.0  # the old snapshot is not a live view


def test_close_is_idempotent():
    world = World(P, n_slots=2)
    world.add(np.array([0]), np.array([[1.0, 0.75]]), np.array([0.0]))
    world.close()
    world.close()
    assert not world.state().alive.any()
    with pytest.raises(RuntimeError, match="closed"):
        world.step(np.zeros((2, 2)))


# ---------------------------------------------------------------------------- bad inputs


@pytest.fixture
def world3():
    world = World(P, n_slots=4)
    world.add(np.array([0, 1, 2]), np.array([[0.5, 0.5], [1.0, 0.5], [1.5, 0.5]]), np.zeros(3))
    yield world
    world.close()


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_command_raises_naming_the_slot(world3, bad):
    cmd = np.zeros((4, 2))
    cmd[2, 1] = bad
    before = world3.state()
    with pytest.raises(ValueError, match="slot 2"):
        world3.step(cmd)
    np.testing.assert_array_equal(world3.state().position, before.position)  # nothing moved


def test_dead_slot_rows_are_ignored(world3):
    cmd = np.zeros((4, 2))
    cmd[3] = [math.nan, 1e9]
    world3.step(cmd)
    assert np.isfinite(world3.state().position).all()


@pytest.mark.parametrize("shape", [(3, 2), (4,), (4, 3), (2, 4), (8,)])
def test_wrong_command_shape_raises(world3, shape):
    with pytest.raises(ValueError, match="shape"):
        world3.step(np.zeros(shape))


def test_non_numeric_command_raises(world3):
    with pytest.raises(ValueError, match="commands"):
        world3.step(np.full((4, 2), "a"))


@pytest.mark.parametrize("slots, match", [
    (np.array([4]), "slot 4"),
    (np.array([-1]), "slot -1"),
    (np.array([3, 3]), "duplicates"),
    (np.array([0]), "slot 0 is occupied"),
    (np.array([3.0]), "integer"),
    (np.array([[3]]), "1-d"),
])
def test_add_rejects_bad_slots(world3, slots, match):
    k = slots.size
    with pytest.raises(ValueError, match=match):
        world3.add(slots, np.tile([1.0, 1.2], (k, 1)), np.zeros(k))


@pytest.mark.parametrize("slots, match", [
    (np.array([4]), "slot 4"),
    (np.array([3]), "slot 3 is empty"),
    (np.array([1, 1]), "duplicates"),
])
def test_remove_rejects_bad_slots(world3, slots, match):
    with pytest.raises(ValueError, match=match):
        world3.remove(slots)
    assert world3.state().alive.sum() == 3


@pytest.mark.parametrize("position, match", [
    ([1.0 + 2 * R - 1e-4, 0.5], "overlaps"),  # touches slot 1
    ([R - 1e-4, 1.0], "inside the arena"),
    ([1.0, 1.5 - R + 1e-4], "inside the arena"),
    ([math.nan, 1.0], "non-finite"),
])
def test_add_rejects_bad_poses(world3, position, match):
    with pytest.raises(ValueError, match=match):
        world3.add(np.array([3]), np.array([position]), np.zeros(1))
    assert world3.state().alive.sum() == 3


def test_add_rejects_robots_overlapping_each_other():
    world = World(P, n_slots=2)
    with pytest.raises(ValueError, match="slot 1.*overlaps"):
        world.add(np.array([0, 1]), np.array([[1.0, 1.0], [1.05, 1.0]]), np.zeros(2))
    assert not world.state().alive.any()
    world.add(np.array([0, 1]), np.array([[1.0, 1.0], [1.0 + 2 * R, 1.0]]), np.zeros(2))  # touching


def test_add_rejects_bad_shapes(world3):
    with pytest.raises(ValueError, match="positions"):
        world3.add(np.array([3]), np.array([1.0, 1.0]), np.zeros(1))
    with pytest.raises(ValueError, match="headings"):
        world3.add(np.array([3]), np.array([[1.0, 1.0]]), np.zeros(2))


# ---------------------------------------------------------------------------- determinism


def scripted_run(steps: int = 400) -> list[WorldState]:
    """A seeded run with joins and leaves; returns the state after every step."""
    rng = np.random.default_rng(42)
    world = World(P, n_slots=30)
    world.add(*grid_poses(24, rng))
    states = []
    for k in range(steps):
        s = world.state()
        if k == 100:
            world.remove(np.array([3, 17, 5]))
        if k == 150:
            world.add(np.array([24, 3, 29]), np.array([[1.0, 1.45 - R], [R + 0.001, 0.75],
                                                        [1.98 - R, 0.05]]),
                      np.array([0.0, 1.0, 2.0]))
        world.step(stress_commands(s, k, rng, "unicycle"))
        states.append(world.state())
    world.close()
    return states


def digest(states: list[WorldState]) -> str:
    h = hashlib.sha256()
    for s in states:
        for v in vars(s).values():
            h.update(np.ascontiguousarray(v).tobytes())
    return h.hexdigest()


def test_determinism_two_worlds_bitwise():
    a, b = scripted_run(), scripted_run()
    for sa, sb in zip(a, b):
        for name in vars(sa):
            assert getattr(sa, name).tobytes() == getattr(sb, name).tobytes(), name


def test_determinism_across_processes():
    code = "from tests.test_physics import scripted_run, digest; print(digest(scripted_run()))"
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([root, *sys.path]))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=root, env=env).stdout.split()[-1]
    assert out == digest(scripted_run())


@pytest.mark.parametrize("actuation", ["unicycle", "holonomic"])
def test_compiled_path_matches_the_public_pymunk_batch_path_bitwise(actuation):
    """The compiled substep loop (pymunk's private C layer) reads, writes and steps exactly as
    the public pymunk.batch path does, in a jam with contacts, joins and leaves."""
    rng = np.random.default_rng(11)
    worlds = [World(P, n_slots=40, actuation=actuation, pymunk_path=p)
              for p in ("compiled", "public")]
    assert [w.compiled for w in worlds] == [True, False]
    poses = grid_poses(36, rng)
    for w in worlds:
        w.add(*poses)
    contacts = 0
    for k in range(150):
        cmd = stress_commands(worlds[0].state(), k, rng, actuation)
        for w in worlds:
            if k == 60:
                w.remove(np.array([3, 17]))
            if k == 90:
                w.add(np.array([37, 3]), np.array([[1.0, 1.45 - R], [R + 0.001, 0.75]]),
                      np.array([0.0, 1.0]))
            w.step(cmd)
        a, b = worlds[0].state(), worlds[1].state()
        for name in vars(a):
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), (k, name)
        contacts += a.robot_contacts.sum()
    assert contacts > 0  # the swarm was jammed: contacts were exercised
    arbiters = physics.batch.Buffer()
    physics.batch.get_space_arbiters(worlds[0]._space, physics._ARBITER_FIELDS, arbiters)
    worlds[0]._get_arbiters.ints.num = 0
    worlds[0]._get_arbiters()
    ints = worlds[0]._get_arbiters.ints
    fast = bytes(physics._ffi.buffer(ints.arr, ints.num * physics._ffi.sizeof("uintptr_t")))
    assert fast == bytes(arbiters.int_buf())


def test_probe_passes_on_the_pinned_pymunk():
    ok, why = physics.compiled_path_status()
    assert ok, why
    assert physics.pymunk.version == physics.PROBED_PYMUNK
    assert World(P, n_slots=2).compiled


def test_failed_probe_warns_once_and_falls_back_to_the_public_path(monkeypatch):
    monkeypatch.setattr(physics, "_layout_problem", lambda: "pmFloatArray layout changed")
    physics.compiled_path_status.cache_clear()
    physics._warn_once.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="pmFloatArray layout changed") as caught:
            worlds = [World(P, n_slots=4) for _ in range(3)]
        assert len([w for w in caught if "compiled path is off" in str(w.message)]) == 1
        assert not any(w.compiled for w in worlds)
        with pytest.raises(ValueError, match="pymunk_path='compiled' is unavailable"):
            World(P, n_slots=4, pymunk_path="compiled")
        fast = World(P, n_slots=4, pymunk_path=physics._PROBE)
        for w in (worlds[0], fast):
            w.add(np.arange(3), np.array([[0.5, 0.5], [0.58, 0.5], [R + 0.001, 1.0]]),
                  np.array([0.0, np.pi, np.pi]))
            for _ in range(20):
                w.step(np.tile([P.max_speed, 0.2], (4, 1)))
        a, b = worlds[0].state(), fast.state()
        for name in vars(a):
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name
    finally:
        physics.compiled_path_status.cache_clear()
        physics._warn_once.cache_clear()


def test_probe_run_failure_is_a_reason_not_a_crash(monkeypatch):
    def broken(steps=30):
        raise OSError("segment of pymunk's C layer moved")

    monkeypatch.setattr(physics, "_compare_paths", broken)
    physics.compiled_path_status.cache_clear()
    try:
        ok, why = physics.compiled_path_status()
        assert not ok and "OSError" in why
    finally:
        physics.compiled_path_status.cache_clear()


def test_world_rejects_an_unknown_pymunk_path():
    with pytest.raises(ValueError, match="pymunk_path"):
        World(P, n_slots=2, pymunk_path="fast")


def test_curve_geometry_imports_without_pymunk():
    code = ("import sys; sys.modules['pymunk'] = None\n"
            "import curve_env, curve_env.curves as c\n"
            "print(round(c.make('circle').length, 3))\n"
            "try:\n    curve_env.parallel_env()\nexcept ImportError as e:\n    print('needs', e.name)")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([root, *sys.path]))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=root, env=env).stdout.split()
    assert out == ["3.142", "needs", "pymunk"]


def test_step_live_rejects_bad_rows_before_anything_moves():
    world = World(P, n_slots=4)
    world.add(np.array([1, 3]), np.array([[0.5, 0.5], [1.5, 0.5]]), np.zeros(2))
    before = world.state().position.copy()
    with pytest.raises(ValueError, match="slot 3: non-finite"):
        world.step_live(np.array([[0.1, 0.0], [np.nan, 0.0]]))
    with pytest.raises(ValueError, match=r"shape \(2, 2\)"):
        world.step_live(np.zeros((4, 2)))
    np.testing.assert_array_equal(world.state().position, before)
    world.step_live(np.array([[0.1, 0.0], [0.1, 0.0]]))
    assert world.state().position[1, 0] > before[1, 0]
