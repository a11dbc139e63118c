"""A Gymnasium view of one learning robot (`curve_env/SingleRobot-v0`).

Description
-----------
Robot `robot_0` of a `CurveTrackingEnv` is the learner; it chooses only its motion. Its
admission messages, and the whole actions of the optional `neighbours` robots, come from the
reference controller (`baselines.ReferencePolicy`), so the task is the paper's single-robot
tracking problem, optionally among well-behaved neighbours.

Action Space
------------
`Box(-1, 1, (2,), float32)`: unicycle (v / v_max, omega / omega_max), or holonomic
(ax, ay) / a_max.

Observation Space
-----------------
The multi-robot env's per-robot observation (`curve_env.spaces`), in its `obs_mode` (the
reference controller behind the view reads the raw rows).

Rewards
-------
The learner's reward from the multi-robot env (its named terms are the info keys
`reward_<term>`, `curve_env.env.REWARD_INFO_KEYS`).

Episode End
-----------
Truncation after `max_cycles` control steps.

Arguments
---------
`neighbours` (reference-driven robots beside the learner, default 0) and every field of
`curve_env.config.EnvConfig` under the same name as in the parallel and AEC views
(`curves`, `max_cycles`, `render_mode`, `infos`, ...), with the defaults `curves="circle"` and
`max_cycles=600`; `n_robots` is 1 + `neighbours`. Unknown keys raise ValueError naming them.

Version History
---------------
- v0: the curve argument is `curves`, as in the parallel view (it was `curve` before).
"""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces

from curve_env.env import CurveTrackingEnv

LEARNER = "robot_0"
DEFAULTS = {"curves": "circle", "max_cycles": 600}
"""config defaults of this view that differ from `EnvConfig`'s (a shorter episode)"""


class SingleRobotEnv(gymnasium.Env):
    """One learner robot, optionally among reference-controlled neighbours."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}

    def __init__(self, neighbours: int = 0, **config) -> None:
        if not isinstance(neighbours, int) or isinstance(neighbours, bool) or neighbours < 0:
            raise ValueError(f"neighbours must be an integer >= 0, got {neighbours!r}")
        if "n_robots" in config:
            raise ValueError("n_robots is 1 + neighbours in the single-robot view; pass neighbours")
        self.obs_mode = config.pop("obs_mode", "raw")
        self.multi = CurveTrackingEnv(**{**DEFAULTS, **config, "n_robots": 1 + neighbours})
        self.render_mode = self.multi.render_mode
        self.observation_space = self.multi.layout.space(self.obs_mode)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._reference = None
        self._obs: dict = {}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self._reference is None:
            from baselines import ReferencePolicy

            self._reference = ReferencePolicy(self.multi)
        self._obs, infos = self.multi.reset(seed=seed, options=options)
        self._reference.reset()
        return self.multi.layout.view(self._obs[LEARNER], self.obs_mode), infos[LEARNER]

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be 2 finite numbers (motion), got {action!r}")
        actions = self._reference(self._obs)
        actions[LEARNER] = actions[LEARNER].copy()
        actions[LEARNER][:2] = np.clip(a, -1.0, 1.0)
        obs, rew, term, trunc, infos = self.multi.step(actions)
        self._obs = {k: v for k, v in obs.items() if k in self.multi.agents}
        return (self.multi.layout.view(obs[LEARNER], self.obs_mode), rew[LEARNER],
                bool(term[LEARNER]), bool(trunc[LEARNER]), infos[LEARNER])

    def render(self):
        return self.multi.render()

    def close(self) -> None:
        self.multi.close()
