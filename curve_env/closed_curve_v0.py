"""PettingZoo-style module: `parallel_env`, `env` (AEC) and `raw_env` for closed-curve tracking."""

from __future__ import annotations

from typing import TYPE_CHECKING

from pettingzoo.utils import parallel_to_aec, wrappers

if TYPE_CHECKING:
    from curve_env.env import CurveTrackingEnv


def parallel_env(**config) -> CurveTrackingEnv:
    """The parallel environment; `config` keys are the fields of `curve_env.config.EnvConfig`."""
    from curve_env.env import CurveTrackingEnv  # here, so `import curve_env` needs no pymunk

    return CurveTrackingEnv(**config)


def raw_env(**config):
    """The AEC form without PettingZoo's order-enforcing wrapper."""
    return parallel_to_aec(parallel_env(**config))


def env(**config):
    """The AEC form, wrapped so misuse (step before reset, ...) raises a clear error."""
    return wrappers.OrderEnforcingWrapper(raw_env(**config))
