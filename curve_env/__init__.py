"""curve_env: multi-robot closed-curve tracking (PettingZoo env, pymunk physics, e-puck robots).

    import curve_env
    env = curve_env.parallel_env(curves="circle", n_robots=6)   # PettingZoo ParallelEnv
    aec = curve_env.env(curves="circle")                          # its AEC form

Importing the package registers the env ids with PettingZoo and Gymnasium; the env modules
(pymunk, scipy) load on first use, so `import curve_env.curves` stays light.
"""

from curve_env.registration import PARALLEL_ID, SINGLE_ROBOT_ID, register_all

__version__ = "0.1.0"
__all__ = ["PARALLEL_ID", "SINGLE_ROBOT_ID", "env", "parallel_env", "raw_env"]

register_all()


def __getattr__(name: str):
    if name in ("env", "parallel_env", "raw_env"):
        from curve_env import closed_curve_v0

        return getattr(closed_curve_v0, name)
    raise AttributeError(f"module 'curve_env' has no attribute {name!r}")
