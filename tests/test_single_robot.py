"""The single-robot view (Gymnasium checker, a reference-driven episode); kwargs of all views."""

from __future__ import annotations

import gymnasium
import numpy as np
import pettingzoo
import pytest
from gymnasium.utils.env_checker import check_env

import curve_env


def test_gymnasium_env_checker():
    env = gymnasium.make(curve_env.SINGLE_ROBOT_ID, max_cycles=50)
    check_env(env.unwrapped, skip_render_check=True)


def test_episode_with_reference_neighbours_truncates():
    env = gymnasium.make(curve_env.SINGLE_ROBOT_ID, neighbours=2, max_cycles=40)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    steps, done = 0, False
    while not done:
        obs, rew, term, trunc, info = env.step(np.zeros(2, dtype=np.float32))
        assert np.isfinite(rew) and "reward_distance" in info
        steps += 1
        done = term or trunc
    assert steps == 40 and trunc


def test_bad_action_and_bad_config():
    env = gymnasium.make(curve_env.SINGLE_ROBOT_ID, max_cycles=10)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="motion"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="neighbours"):
        gymnasium.make(curve_env.SINGLE_ROBOT_ID, neighbours=-1)
    with pytest.raises(ValueError, match="n_robots"):
        gymnasium.make(curve_env.SINGLE_ROBOT_ID, n_robots=3)


@pytest.mark.parametrize("make", [
    lambda **kw: curve_env.parallel_env(**kw),
    lambda **kw: curve_env.env(**kw),
    lambda **kw: pettingzoo.make("parallel", curve_env.PARALLEL_ID, **kw),
    lambda **kw: pettingzoo.make("aec", curve_env.PARALLEL_ID, **kw),
    lambda **kw: gymnasium.make(curve_env.SINGLE_ROBOT_ID, **kw),
])
def test_views_share_kwarg_names_and_reject_unknown_ones(make):
    env = make(curves=["circle", "ellipse"], max_cycles=20, infos="light", dead_actions="raise")
    base = env.unwrapped
    cfg = (base.multi if hasattr(base, "multi") else getattr(base, "env", base)).cfg
    assert len(cfg.curves) == 2 and cfg.infos == "light" and cfg.dead_actions == "raise"
    with pytest.raises(ValueError, match="curve_typo"):
        make(curves="circle", curve_typo=1)
