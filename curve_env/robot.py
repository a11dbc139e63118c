"""Robot description (an e-puck by default) and the differential-drive wheel limit."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

PARAM_BOUNDS: dict[str, tuple[float, float]] = {
    "radius": (0.005, 0.5),
    "mass": (1e-3, 1e3),
    "wheel_radius": (1e-3, 0.5),
    "axle_length": (1e-3, 1.0),
    "max_wheel_speed": (1e-2, 1e3),
    "max_accel": (1e-3, 1e3),
    "holonomic_max_speed": (1e-3, 10.0),
}
"""inclusive (low, high) of each `RobotParams` field, in its unit. Why: a radius of 5 mm keeps a
diameter above twice the largest travel per physics substep the env accepts (so two robots
cannot pass through each other within one substep) and above the 5 mm overlap the physics
tests allow; 0.5 m is a large mobile robot. All forces scale with the mass, so its range only
keeps pymunk's impulses well conditioned. The lower speed limits keep `max_speed` >= 1e-5 m/s,
the scale of the reward's speed term (so that term stays below ~10^7); the upper ones are far
beyond wheeled robots and still subject to the env's per-substep travel bound."""


@dataclass(frozen=True)
class RobotParams:
    """Body, wheels and actuation limits of one robot; defaults describe an e-puck.

    A differential-drive robot with wheel rim speeds v_r, v_l has forward speed
    v = (v_r + v_l) / 2 and turn rate omega = (v_r - v_l) / axle_length. Every field must be a
    finite number within its `PARAM_BOUNDS` range: `validate` (run on construction) raises
    `ValueError` naming the field otherwise.
    """

    radius: float = 0.035
    """body radius [m] (e-puck: 70 mm diameter)"""
    mass: float = 0.15
    """body mass [kg]"""
    wheel_radius: float = 0.0205
    """wheel radius [m]"""
    axle_length: float = 0.053
    """distance between the two wheels' contact points [m]"""
    max_wheel_speed: float = 6.28
    """wheel angular speed limit [rad/s] (e-puck: about one turn per second)"""
    max_accel: float = 2.0
    """holonomic actuation: acceleration command limit, norm of (ax, ay) [m/s^2]"""
    holonomic_max_speed: float = 0.5
    """holonomic actuation: speed limit of the point mass [m/s]"""

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise `ValueError` naming the first field that is not a finite number > 0 within
        its `PARAM_BOUNDS` range."""
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"RobotParams.{f.name} must be a number, got {value!r}")
            low, high = PARAM_BOUNDS[f.name]
            # comparisons, not float(): an int of any size compares exactly, never overflows
            if not (isinstance(value, int) or math.isfinite(value)) or not 0.0 < value:
                raise ValueError(f"RobotParams.{f.name} must be finite and > 0, got {value!r}")
            if not low <= value <= high:
                shown = f"{value:.6g}" if isinstance(value, float) or abs(value) < 10**30 \
                    else f"an integer of {value.bit_length()} bits"
                raise ValueError(f"RobotParams.{f.name} must be in [{low:g}, {high:g}], got {shown}")

    @functools.cached_property  # once per instance: the env reads it every step
    def max_speed(self) -> float:
        """forward speed with both wheels at their limit [m/s] (e-puck: about 0.1287)"""
        return self.max_wheel_speed * self.wheel_radius

    @functools.cached_property
    def max_omega(self) -> float:
        """turn rate on the spot with the wheels at opposite limits [rad/s] (e-puck: about 4.86)"""
        return 2.0 * self.max_speed / self.axle_length


def wheel_limit(
    v: ArrayLike, omega: ArrayLike, params: RobotParams
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Scale unicycle commands so that neither wheel exceeds its rim speed limit.

    `v` [m/s] and `omega` [rad/s] broadcast against each other (any shape). A command whose
    faster wheel, |v| + |omega| * axle_length / 2, exceeds `params.max_speed` is multiplied by
    the one factor that brings that wheel to the limit, so the ratio v : omega (the path's
    curvature) is kept; commands within the limits are returned unchanged.
    """
    if (type(v) is np.ndarray and type(omega) is np.ndarray and v.ndim == 1
            and v.shape == omega.shape and v.dtype == omega.dtype == np.float64):
        # 1-d float64 columns (the physics' own commands): straight to the kernel, no copies
        return _wheel_limit(v, omega, params.max_speed, 0.5 * params.axle_length)
    v, omega = np.asarray(v, dtype=np.float64), np.asarray(omega, dtype=np.float64)
    if v.shape != omega.shape:
        v, omega = np.broadcast_arrays(v, omega)
    v_out, omega_out = _wheel_limit(np.ascontiguousarray(v).reshape(-1),
                                    np.ascontiguousarray(omega).reshape(-1), params.max_speed,
                                    0.5 * params.axle_length)
    return v_out.reshape(v.shape), omega_out.reshape(v.shape)


@numba.njit(cache=True, inline="always")
def wheel_limit_one(v, omega, max_speed, half_axle):  # pragma: no cover
    """`wheel_limit` of one command (v [m/s], omega [rad/s]) for compiled callers; half_axle
    = axle_length / 2 [m]."""
    fastest_wheel = abs(v) + abs(omega) * half_axle
    if fastest_wheel > max_speed:
        scale = max_speed / fastest_wheel
        return v * scale, omega * scale
    return v, omega


@numba.njit(cache=True)
def _wheel_limit(v, omega, max_speed, half_axle):  # pragma: no cover
    """`wheel_limit` of 1-d arrays."""
    v_out = np.empty_like(v)
    omega_out = np.empty_like(omega)
    for i in range(v.shape[0]):
        v_out[i], omega_out[i] = wheel_limit_one(v[i], omega[i], max_speed, half_axle)
    return v_out, omega_out


def wheel_limit_rows(commands: NDArray[np.float64], params: RobotParams) -> NDArray[np.float64]:
    """`wheel_limit` of unicycle rows (v [m/s], omega [rad/s]) as a float64 (n, 2) array, into
    a new (n, 2) array: one pass, no column views or stacking."""
    out = np.empty((commands.shape[0], 2))  # not the kernel's own: that costs boxing
    _wheel_limit_rows(commands, params.max_speed, 0.5 * params.axle_length, out)
    return out


@numba.njit(cache=True)
def _wheel_limit_rows(commands, max_speed, half_axle, out):  # pragma: no cover
    """`wheel_limit_rows`: each row through `wheel_limit_one`, into `out` (n, 2)."""
    for i in range(commands.shape[0]):
        out[i, 0], out[i, 1] = wheel_limit_one(commands[i, 0], commands[i, 1], max_speed,
                                               half_axle)


@numba.njit(cache=True)
def _unicycle_commands(motion, max_speed, max_omega, half_axle, out):  # pragma: no cover
    """Unicycle (v [m/s], omega [rad/s]) rows (n, 2) of `drive_commands` into `out`, in one
    pass: each row's scaled motion through `wheel_limit_one`, the operations of
    `wheel_limit`."""
    for i in range(motion.shape[0]):
        out[i, 0], out[i, 1] = wheel_limit_one(motion[i, 0] * max_speed, motion[i, 1] * max_omega,
                                               max_speed, half_axle)


def drive_commands(motion: NDArray, robot: RobotParams, actuation: str) -> NDArray:
    """Physics commands (n, 2) from normalised motion actions (n, 2) in [-1, 1]: unicycle
    (v [m/s], omega [rad/s]) scaled so neither wheel exceeds its limit, holonomic (ax, ay)
    [m/s^2] with |a| <= max_accel."""
    if actuation == "unicycle":
        out = np.empty((motion.shape[0], 2))  # not the kernel's own: that costs boxing
        _unicycle_commands(motion, robot.max_speed, robot.max_omega, 0.5 * robot.axle_length,
                           out)
        return out
    acc = motion * robot.max_accel
    norm = np.hypot(acc[:, 0], acc[:, 1])
    over = norm > robot.max_accel
    acc[over] *= (robot.max_accel / norm[over])[:, None]
    return acc
