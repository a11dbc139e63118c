"""The curves (tasks) of a config: loaded, resampled, and each one's capacity and spacing."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from curve_env.config import EnvConfig
from curve_env.curves import Curve, load


@dataclass(frozen=True)
class Tasks:
    """Curves with the paper's capacity: a curve of length L takes N = floor(L / u_d) robots,
    and u_d is adjusted to L / N so that N is whole."""

    curves: tuple[Curve, ...]
    lengths: NDArray[np.float64]
    """(C,) L [m]"""
    capacities: NDArray[np.int64]
    """(C,) N >= 1"""
    spacings: NDArray[np.float64]
    """(C,) adjusted u_d = L / N [m]"""


def load_tasks(specs: Sequence[Any], cfg: EnvConfig) -> Tasks:
    """Load each spec (checked for the config's arena and robot), resample it to
    `cfg.curve_resolution` points if set, and take its requested spacing or `cfg.spacing`."""
    curves = []
    for spec in specs:
        curve = load(spec, arena=cfg.arena, robot_radius=cfg.robot.radius)
        if cfg.curve_resolution:
            curve = curve.resample(cfg.curve_resolution)
        curves.append(curve)
    lengths = np.array([c.length for c in curves])
    requested = np.array([c.spacing or cfg.spacing for c in curves])
    capacities = np.maximum(1, np.floor(lengths / requested + 1e-9)).astype(np.int64)
    return Tasks(curves=tuple(curves), lengths=lengths, capacities=capacities,
                 spacings=lengths / capacities)
