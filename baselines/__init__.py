"""The paper's decentralized controller and admission protocol, as the reference policy.

    from baselines import ReferencePolicy
    policy = ReferencePolicy(env, preset="epuck")   # "paper" for holonomic point masses
"""

from baselines.presets import EPUCK, PAPER, PRESETS, Preset
from baselines.policy import ReferencePolicy

__all__ = ["EPUCK", "PAPER", "PRESETS", "Preset", "ReferencePolicy"]
