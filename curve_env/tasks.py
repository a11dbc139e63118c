"""The curves (tasks) of a config: loaded, resampled, and each one's capacity, spacing and, for
implicit curves, the field f the paper's law (eqs. 2-6) descends."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from curve_env.config import EnvConfig
from curve_env.curves import Curve, ImplicitCurve, load

CAPACITY_TOLERANCE = 1e-9
"""relative tolerance of N = floor(L / u_d): a length within 1e-9 L of an exact multiple of the
spacing counts as that multiple, so rounding noise in L or u_d (a built-in's u_d is L / N
computed in floats) never loses a robot; a real shortfall of a robot is a relative 1 / N"""
MAX_CAPACITY = 100_000
"""largest capacity N a curve may have: far beyond any arena, and int64-safe"""
FIELD_STEP = 1e-3
"""offset from the curve's vertices at which the sign of f is read [m]: inside the curve's
clearance (`check_for_robots` keeps parts a robot diameter apart)"""


@dataclass(frozen=True)
class ImplicitField:
    """f and grad f of an implicit curve, multiplied by `sign` so that f > 0 outside (the
    paper's convention, eq. 5), whatever the sign convention of the user's expression."""

    curve: ImplicitCurve
    sign: float
    """+1 or -1"""

    @classmethod
    def of(cls, curve: ImplicitCurve) -> ImplicitField:
        """The field of `curve`, its sign read just outside and inside its vertices."""
        v = curve.vertices
        t = curve.tangent(curve.arc[:-1])  # (M, 2) vertex tangents, direction of travel
        outward = curve.orientation * np.stack((t[:, 1], -t[:, 0]), axis=1)  # right of a CCW curve
        rise = curve.value(v + FIELD_STEP * outward) - curve.value(v - FIELD_STEP * outward)
        return cls(curve, 1.0 if float(np.nanmean(rise)) >= 0.0 else -1.0)

    def evaluate(self, points: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """f (n,) and grad f (n, 2), world frame, at `points` (n, 2) [m]; non-finite values
        (an expression undefined at a point) are returned as 0."""
        f = self.sign * self.curve.value(points)
        g = self.sign * self.curve.gradient(points)
        return (np.where(np.isfinite(f), f, 0.0),
                np.where(np.isfinite(g).all(axis=1)[:, None], g, 0.0))


@dataclass(frozen=True)
class Tasks:
    """Curves with the paper's capacity: a curve whose spec has length L takes
    N = floor(L / u_d) robots (`CAPACITY_TOLERANCE`); u_d is adjusted to L_p / N, L_p the length
    of the polyline the robots run on (the spec's curve resampled to `curve_resolution` points),
    so that N robots spaced u_d fill it exactly."""

    curves: tuple[Curve, ...]
    lengths: NDArray[np.float64]
    """(C,) L_p of each curve's polyline [m]"""
    capacities: NDArray[np.int64]
    """(C,) N >= 1, from the spec's length (the same at every `curve_resolution`)"""
    spacings: NDArray[np.float64]
    """(C,) adjusted u_d = L_p / N [m]"""
    fields: tuple[ImplicitField | None, ...]
    """(C,) the field f of each implicit curve (None for the other kinds), from the spec's
    curve, not the resampled polyline"""


def load_tasks(specs: Sequence[Any], cfg: EnvConfig) -> Tasks:
    """Load each spec (checked for the config's arena and robot), take its requested spacing
    or `cfg.spacing` and count its capacity on the spec's own curve, then resample it to
    `cfg.curve_resolution` points if set.

    A spacing below two robot radii cannot be held (robots would overlap) and raises
    `ValueError`, as does a capacity above `MAX_CAPACITY`: N is always a small int64.
    """
    _check_spacing(cfg.spacing, "spacing", cfg)
    curves, capacities, fields = [], [], []
    for i, spec in enumerate(specs):
        loaded = load(spec, arena=cfg.arena, robot_radius=cfg.robot.radius)
        capacities.append(_capacity(loaded, i, cfg))
        fields.append(ImplicitField.of(loaded) if isinstance(loaded, ImplicitCurve) else None)
        curves.append(loaded.resample(cfg.curve_resolution) if cfg.curve_resolution else loaded)
    lengths = np.array([c.length for c in curves])
    caps = np.array(capacities, dtype=np.int64)
    return Tasks(curves=tuple(curves), lengths=lengths, capacities=caps,
                 spacings=lengths / caps, fields=tuple(fields))


def _capacity(curve: Curve, index: int, cfg: EnvConfig) -> int:
    """N = floor(L / u_d) >= 1 of the loaded `curve` (spec `index` of the config)."""
    if curve.spacing is not None:
        requested, name = curve.spacing, f"curves[{index}] spacing"
    else:
        requested, name = cfg.spacing, "spacing"
    _check_spacing(requested, f"{name} (curve {curve.name!r})", cfg)
    ratio = curve.length / requested
    if not ratio <= MAX_CAPACITY:
        raise ValueError(f"{name} {requested!r} m gives curve {curve.name!r} (L = "
                         f"{curve.length:.6g} m) a capacity of {ratio:.3g} robots, above "
                         f"{MAX_CAPACITY}")
    return max(1, math.floor(ratio * (1.0 + CAPACITY_TOLERANCE)))


def _check_spacing(spacing: float, name: str, cfg: EnvConfig) -> None:
    floor = 2.0 * cfg.robot.radius
    if not spacing >= floor:
        raise ValueError(f"{name} must be >= 2 robot radii ({floor:g} m) so that robots spaced "
                         f"by it do not overlap, got {spacing!r} m")


def field_at(fields: Sequence[ImplicitField | None], curve: NDArray[np.int64],
             position: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """f (n,) and grad f (n, 2) (world frame) of each row's curve `curve` (n,) at its
    `position` (n, 2) [m]; zero for rows whose curve is not implicit (or -1)."""
    n = curve.shape[0]
    f, g = np.zeros(n), np.zeros((n, 2))
    for ci, field in enumerate(fields):
        if field is None:
            continue
        m = curve == ci
        if m.any():
            f[m], g[m] = field.evaluate(position[m])
    return f, g
