"""Closed polyline through the user's points, kept exactly (optionally a density speed profile)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from curve_env.curves.base import Curve, SpeedProfile
from curve_env.curves.validate import as_points


def polyline(
    points: ArrayLike,
    *,
    name: str = "polyline",
    spacing: float | None = None,
    speed_profile: SpeedProfile = None,
    spec: dict[str, Any] | None = None,
) -> Curve:
    """Closed polyline through `points` (n, 2) [m] in travel order; a repeated first point at the
    end is dropped. `speed_profile="density"` makes robots slower where points are denser."""
    pts = as_points(points, f"{name}: points", min_count=3)  # (n, 2)
    if len(pts) > 3 and np.array_equal(pts[0], pts[-1]):
        pts = pts[:-1]
    if spec is None:
        spec = {"type": "polyline", "name": name, "points": pts.tolist()}
        if spacing is not None:
            spec["spacing"] = spacing
        if speed_profile is not None and not callable(speed_profile):
            spec["speed_profile"] = speed_profile
    return Curve(pts, name=name, spacing=spacing, speed_profile=speed_profile, spec=spec)
