"""The reference policy's compiled fast path (`baselines.fastpath`) against its per-robot path:
the same observations must give the same actions, step by step, through admission traffic,
refusals, joins and leaves, both presets, both laws and both actuations."""

from __future__ import annotations

import numpy as np
import pytest

from baselines import ReferencePolicy
from baselines.admission import RobotProtocol
from baselines.presets import get, paper_env_config
from curve_env.env import CurveTrackingEnv

TWO_CURVES = [
    {"type": "builtin", "name": "circle", "params": {"center": [0.5, 0.75], "radius": 0.35},
     "spacing": 0.43},
    {"type": "builtin", "name": "circle", "params": {"center": [1.5, 0.75], "radius": 0.3},
     "spacing": 0.47},
]
"""capacities 5 and 4: 12 robots give requests, ring passes, refusals and waiting robots"""

CASES = {
    "two curves, refusals and a retry": ({"curves": TWO_CURVES, "n_robots": 12}, "epuck", 1, 500),
    "two curves, paper protocol, leave and join": (
        {"curves": TWO_CURVES, "n_robots": 12,
         "schedule": [{"t": 8, "remove": 2}, {"t": 12, "add": 2}]},
        get("epuck", protocol="paper"), 2, 400),
    "circle full, joins and leaves": (
        {"curves": "circle", "n_robots": 12,
         "schedule": [{"t": 3, "add": 2}, {"t": 6, "remove": 2}, {"t": 9, "add": 1}]},
        "epuck", 5, 300),
    "implicit law, peanut": ({"curves": "peanut", "n_robots": 16},
                             get("epuck", law="implicit"), 8, 200),
    "paper preset, holonomic": ({**paper_env_config(curves=TWO_CURVES), "n_robots": 12},
                                "paper", 3, 300),
    "crowded circle": ({"curves": "circle", "n_robots": 40}, "epuck", 0, 150),
}


@pytest.mark.parametrize("case", list(CASES))
def test_fast_path_gives_the_per_robot_actions(case, monkeypatch):
    config, preset, seed, steps = CASES[case]
    env = CurveTrackingEnv(**{**config, "max_cycles": steps})
    fast, slow = ReferencePolicy(env, preset), ReferencePolicy(env, preset, fast=False)
    assert fast.fast and not slow.fast
    protocol_steps = {"fast": 0}
    step = RobotProtocol.step

    def counting(self, view, now):
        if fast._protocols.get(view.uid) is self:
            protocol_steps["fast"] += 1
        return step(self, view, now)

    monkeypatch.setattr(RobotProtocol, "step", counting)
    obs, _ = env.reset(seed=seed)
    fast.reset()
    slow.reset()
    robot_steps = messages = 0
    while env.agents:
        a, b = fast(obs), slow(obs)
        assert list(a) == list(b)
        for name in a:
            np.testing.assert_array_equal(a[name], b[name], err_msg=f"{name} at step {env._cycle}")
        robot_steps += len(a)
        messages += sum(int(x[3] > -0.6) for x in a.values())
        obs, *_ = env.step(a)
    env.close()
    assert set(fast._protocols) == set(slow._protocols)
    # both paths of the fast policy were taken, and messages went out
    assert 0 < protocol_steps["fast"] < robot_steps
    assert messages > 0
