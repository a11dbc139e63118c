"""The reference policy's compiled path (`baselines.fastpath`) against its per-robot path
(`RobotProtocol` objects and the numpy laws, `fast=False`): the same observations must give the
same actions, step by step, through admission traffic, refusals, joins and leaves, both presets,
both laws, both actuations and growing protocol lists."""

from __future__ import annotations

import numpy as np
import pytest

from baselines import ReferencePolicy
from baselines.fastpath import ProtocolState
from baselines.presets import get, paper_env_config
from curve_env.env import CurveTrackingEnv
from curve_env.spaces import MsgType

TWO_CURVES = [
    {"type": "builtin", "name": "circle", "params": {"center": [0.5, 0.75], "radius": 0.35},
     "spacing": 0.43},
    {"type": "builtin", "name": "circle", "params": {"center": [1.5, 0.75], "radius": 0.3},
     "spacing": 0.47},
]
"""capacities 5 and 4: 12 robots give requests, ring passes, refusals and waiting robots"""

CLOCKWISE = [[0.4, 0.4], [0.4, 1.1], [1.6, 1.1], [1.6, 0.4]]
"""a rectangle given clockwise (travel follows the points)"""

CASES = {
    "two curves, refusals and retries": ({"curves": TWO_CURVES, "n_robots": 12}, "epuck", 1, 700),
    "two curves, paper protocol, leave and join": (
        {"curves": TWO_CURVES, "n_robots": 12, "protocol": "paper",
         "schedule": [{"t": 8, "remove": 2}, {"t": 12, "add": 2}]},
        get("epuck", protocol="paper"), 2, 400),
    "two curves, short protocol": (
        {"curves": TWO_CURVES, "n_robots": 12, "protocol": "paper"},
        get("epuck", protocol="short"), 1, 500),
    "safe protocol, lossy delayed radio, joins and leaves": (
        {"curves": TWO_CURVES, "n_robots": 12, "message_loss": 0.2, "message_delay": 2,
         "protocol": "safe", "referee": False,
         "schedule": [{"t": 6, "remove": 2}, {"t": 9, "add": 3}]},
        get("epuck", hop_timeout=0.2), 4, 500),
    "safe protocol, the admission benchmark's joins and leaves (busy answers, give-ups)": (
        {"curves": TWO_CURVES, "n_robots": 12, "protocol": "safe", "referee": False,
         "schedule": [{"t": 8, "remove": 2}, {"t": 10, "add": 3}, {"t": 16, "remove": 2},
                      {"t": 18, "add": 2}]},
        "epuck", 2, 600),
    "safe protocol, a circle filling up (requesters queued for one count)": (
        {"curves": "circle", "n_robots": 13, "protocol": "safe"}, "epuck", 7, 600),
    "safe protocol, paper preset, holonomic (sliding requesters, acceleration law)": (
        {**paper_env_config(curves=TWO_CURVES), "n_robots": 12, "protocol": "safe"},
        "paper", 3, 400),
    "safe protocol, peanut filling up (entry beside the asked robot, chain memory)": (
        {"curves": "peanut", "n_robots": 16, "protocol": "safe"}, "epuck", 7, 800),
    "circle full, joins and leaves": (
        {"curves": "circle", "n_robots": 12,
         "schedule": [{"t": 3, "add": 2}, {"t": 6, "remove": 2}, {"t": 9, "add": 1}]},
        "epuck", 5, 300),
    "implicit law, peanut": ({"curves": "peanut", "n_robots": 16},
                             get("epuck", law="implicit"), 8, 200),
    "paper preset, holonomic": ({**paper_env_config(curves=TWO_CURVES), "n_robots": 12},
                                "paper", 3, 300),
    "crowded circle": ({"curves": "circle", "n_robots": 40}, "epuck", 0, 150),
    "implicit acceleration law, omega in m, no feed-forward": (
        {"curves": ["ellipse", "peanut"], "n_robots": 10},
        get("paper", law="implicit", omega=0.004, omega_unit="m", turn_feedforward=False,
            K=40.0, K_u=40.0, K_r=200.0), 4, 200),
    "implicit law, the curve's own f beside a parametric curve": (
        {"curves": ["peanut", "circle"], "n_robots": 12},
        get("epuck", law="implicit", implicit_field="f"), 6, 200),
    "paper implicit law, own f, holonomic, paper rate": (
        {**paper_env_config(curves="implicit_loop"), "n_robots": 10},
        get("paper", law="implicit"), 2, 300),
    "implicit law on a clockwise polyline (signed distance, omega < 0)": (
        {"curves": [{"type": "polyline", "points": CLOCKWISE}], "n_robots": 6},
        get("epuck", law="implicit", implicit_field="f"), 4, 200),
    "points look-ahead on a speed profile": (
        {"curves": "station_loop", "n_robots": 6, "desired_speed": 0.06},
        get("epuck", omega=2.0, omega_unit="points", K=60.0), 3, 200),
}


@pytest.mark.parametrize("case", list(CASES))
def test_fast_path_gives_the_per_robot_actions(case):
    config, preset, seed, steps = CASES[case]
    env = CurveTrackingEnv(**{**config, "max_cycles": steps})
    fast, slow = ReferencePolicy(env, preset), ReferencePolicy(env, preset, fast=False)
    assert fast.fast and not slow.fast
    obs, _ = env.reset(seed=seed)
    fast.reset()
    slow.reset()
    if case == "crowded circle":  # lists start as short as the inbox: they grow mid-episode
        fast._state = ProtocolState(4, fast.n_curves, capacity=env.layout.n_inbox)
    kinds = set()
    while env.agents:
        a, b = fast(obs), slow(obs)
        assert list(a) == list(b)
        for name in a:
            np.testing.assert_array_equal(a[name], b[name], err_msg=f"{name} at step {env._cycle}")
            m = env.decode_action(a[name])[2]
            kinds.add((m.type, m.b0, m.b1) if m.type == MsgType.RING else m.type)
        assert fast.protocol_uids() == slow.protocol_uids()
        obs, *_ = env.step(a)
    env.close()
    assert {MsgType.REQUEST, MsgType.REPLY} <= kinds
    if "filling up" in case:  # a chain is counted in one leg, out and back
        assert {(MsgType.RING, False, True), (MsgType.RING, True, True)} <= kinds
    if case == "crowded circle":
        assert fast._state.capacity > env.layout.n_inbox and fast._state.size > 4
