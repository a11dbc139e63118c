"""curve_env: multi-robot closed-curve tracking (PettingZoo env, pymunk physics, e-puck robots).

    import curve_env
    env = curve_env.parallel_env(curves="circle", n_robots=6)   # PettingZoo ParallelEnv
    aec = curve_env.env(curves="circle")                          # its AEC form
    vec = curve_env.batched_env(64, curves="circle")              # 64 arenas, (B, S, ...) arrays

Importing the package registers the env ids with PettingZoo and Gymnasium. The env class is
imported eagerly: the submodule `curve_env.env` would otherwise take the name `curve_env.env` (the
AEC function) when first imported. Without pymunk the curve geometry (`curve_env.curves`) still
imports; making an env then raises the ImportError.
"""

from curve_env.numba_cache import refresh as _refresh_numba_cache

_refresh_numba_cache()  # before any kernel loads: numba does not see other files change

try:
    import curve_env.env  # noqa: F401  (binds the submodule first; the function rebinds the name)
except ImportError as _err:
    if not (_err.name or "").startswith("pymunk"):
        raise
from curve_env.closed_curve_v0 import env, parallel_env, raw_env

try:
    from curve_env.batched_env import batched_env
except ImportError as _err:
    if not (_err.name or "").startswith("pymunk"):
        raise
from curve_env.registration import PARALLEL_ID, SINGLE_ROBOT_ID, register_all

__version__ = "0.1.0"
__all__ = ["PARALLEL_ID", "SINGLE_ROBOT_ID", "batched_env", "env", "parallel_env", "raw_env"]

register_all()
