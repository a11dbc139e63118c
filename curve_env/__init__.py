"""curve_env: multi-robot closed-curve tracking (PettingZoo env, pymunk physics, e-puck robots).

    import curve_env
    env = curve_env.parallel_env(curves="circle", n_robots=6)   # PettingZoo ParallelEnv
    aec = curve_env.env(curves="circle")                          # its AEC form

Importing the package registers the env ids with PettingZoo and Gymnasium. The functions are
imported eagerly: the submodule `curve_env.env` (the env class) would otherwise take the name
`curve_env.env` when first imported.
"""

from curve_env.closed_curve_v0 import env, parallel_env, raw_env
from curve_env.registration import PARALLEL_ID, SINGLE_ROBOT_ID, register_all

__version__ = "0.1.0"
__all__ = ["PARALLEL_ID", "SINGLE_ROBOT_ID", "env", "parallel_env", "raw_env"]

register_all()
