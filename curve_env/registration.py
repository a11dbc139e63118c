"""Registers curve_env with PettingZoo's registry and Gymnasium's (done on `import curve_env`)."""

from __future__ import annotations

PARALLEL_ID = "curve_env/ClosedCurve-v0"
SINGLE_ROBOT_ID = "curve_env/SingleRobot-v0"


def register_all() -> None:
    """Register the parallel and AEC forms with PettingZoo and the single-robot env with Gymnasium."""
    import gymnasium
    import pettingzoo

    if PARALLEL_ID not in pettingzoo.parallel_registry:
        pettingzoo.register("parallel", PARALLEL_ID, entry_point="curve_env.closed_curve_v0:parallel_env")
    if PARALLEL_ID not in pettingzoo.aec_registry:
        pettingzoo.register("aec", PARALLEL_ID, entry_point="curve_env.closed_curve_v0:env")
    if SINGLE_ROBOT_ID not in gymnasium.registry:
        gymnasium.register(SINGLE_ROBOT_ID, entry_point="curve_env.single_robot:SingleRobotEnv")
