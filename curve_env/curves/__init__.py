"""Closed-curve geometry: arc length, projection and loaders for every curve kind.

Every curve is a `Curve`: a closed polyline in travel order (the user's points for polylines;
within about 1e-7 m of the true curve for B-splines, parametric, implicit and built-in shapes).

```python
from curve_env import curves
c = curves.make("warehouse_loop")            # or curves.load("my_curve.json")
proj = c.project(positions)                  # (N, 2) [m] -> u*, closest point, signed distance
proj = c.project(positions, hint=proj.u)     # local search from the previous u*
```
"""

from curve_env.curves.base import Curve, Projection
from curve_env.curves.builtin import available, make
from curve_env.curves.implicit import ImplicitCurve
from curve_env.curves.io import load, save
from curve_env.curves.validate import CurveError

__all__ = [
    "Curve",
    "CurveError",
    "ImplicitCurve",
    "Projection",
    "available",
    "load",
    "make",
    "save",
]
