"""The paper's decentralized controller and admission protocol, as the reference policy.

    from baselines import ReferencePolicy
    policy = ReferencePolicy(env, preset="epuck")   # "paper" for holonomic point masses

For the paper's own setting (holonomic, 400-point curves, 50 Hz, its implied speed) build the
env with `CurveTrackingEnv(**paper_env_config(curves=..., n_robots=...))`.
"""

from baselines.policy import ReferencePolicy
from baselines.presets import EPUCK, PAPER, PRESETS, Preset, paper_env_config

__all__ = ["EPUCK", "PAPER", "PRESETS", "Preset", "ReferencePolicy", "paper_env_config"]
