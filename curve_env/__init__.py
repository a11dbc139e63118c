"""curve_env: multi-robot closed-curve tracking (PettingZoo env, pymunk physics, e-puck robots)."""

__version__ = "0.1.0"
