"""Stable-Baselines3 VecEnv over `curve_env.batched.BatchedSim`: many arenas stepped together.

`BatchedCurveVecEnv(env_config, n_arenas=B)` is the training form of `CurveVecEnv(env_config,
obs_mode="motion")` for a fixed robot set: one SB3 index per robot (`num_envs = B * n`, row =
arena * n + robot, one policy shared by every robot), action `Box(-1, 1, (2,))` = (v / v_max,
omega / omega_max) (the env's action indices 0..1), and the same observation space and meaning
(`ObsTransform(..., "motion")` of the env's observation). A policy trained on it is evaluated in
`CurveTrackingEnv` through `CurveVecEnv` or `training.evaluate` as it is.

How it differs from `CurveVecEnv`
---------------------------------
* physics: `BatchedSim`'s own numba rigid-disc simulator instead of pymunk (the same robot,
  arena, substeps, drive limits and friction; bitwise the same free motion, contacts
  within about a millimetre of pymunk's);
* no admission protocol and no messages: every robot is admitted to its arena's curve from the
  first step (so n <= the curve's capacity N), the message reward term is always 0 and there is
  no comms source; the policy sees what an admitted robot of `CurveVecEnv` sees;
* a fixed robot set: no schedule, joins or leaves, hence no empty slots (`active` is all True);
* infos are empty dicts except at episode ends; the last step's reward terms are in
  `last_terms` ({name: (num_envs,)}) instead of `infos[i]["reward_terms"]`.

Episode end: every arena truncates after `max_cycles` steps; its robots' dones are True with
`terminal_observation`, `TimeLimit.truncated=True` and `episode` = {r, l, t} as SB3's Monitor
writes it, and their observation is the first one of the arena's next episode. Seeds: arena b
is seeded `seed + b` at the first reset (or from `VecEnv.seed(s)`: robot index b * n's seed),
afterwards it continues its own generator.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import gymnasium
import numba
import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv

from curve_env.batched import BatchedSim
from curve_env.spaces import FINE_DISTANCE
from training.vec_env import ObsTransform


class BatchedCurveVecEnv(VecEnv):
    """B arenas x n robots as one SB3 VecEnv of B n robot indices (see the module docstring).

    Arguments:
        env_config: `curve_env.config.EnvConfig` keys (one curve, no schedule, unicycle).
        n_arenas: B >= 1.
        seed: arena b's first episode is seeded `seed + b` (None: fresh entropy).
        arena_curves: optional curve specs, arena b tracks `arena_curves[b % len]`.
    """

    def __init__(self, env_config: dict[str, Any] | None = None, n_arenas: int = 1,
                 seed: int | None = 0, arena_curves: Sequence[Any] | None = None) -> None:
        self.sim = BatchedSim(n_arenas, env_config, seed=seed, arena_curves=arena_curves)
        self.render_mode = None
        self.n_arenas = self.sim.n_arenas
        self.n_robots = self.sim.n_robots
        self.transform = ObsTransform(self.sim.layout, "motion")
        self._idx = np.asarray(self.transform._idx, dtype=np.int64)
        self._scale = np.asarray(self.transform._scale, dtype=np.float32)
        self._d = self.sim.layout["curve_distance"].start
        act_space = gymnasium.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        super().__init__(self.sim.n_rows, self.transform.space(), act_space)
        self._base_seed = seed
        self._seeded = False
        self._actions: NDArray | None = None
        self._ep_return = np.zeros(self.num_envs)
        self._ep_length = np.zeros(self.num_envs, dtype=np.int64)
        self._t0 = time.time()
        self.last_terms: dict[str, NDArray[np.float64]] = {}

    # --------------------------------------------------------------- SB3 VecEnv API
    def reset(self) -> NDArray[np.float32]:
        n = self.n_robots
        seeds = [self._seeds[b * n] for b in range(self.n_arenas)]
        if not self._seeded and self._base_seed is not None:
            seeds = [self._base_seed + b if s is None else s for b, s in enumerate(seeds)]
        self._seeded = True
        obs = self.sim.reset(seeds)
        self._reset_seeds()
        self._reset_options()
        self._ep_return[:] = 0.0
        self._ep_length[:] = 0
        return self._motion(obs)

    def step_async(self, actions: NDArray) -> None:
        a = np.asarray(actions)
        if a.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {a.shape}")
        self._actions = a

    def step_wait(self):
        if self._actions is None:
            raise ValueError("step_async() must come before step_wait()")
        res = self.sim.step(self._actions)
        self._actions = None
        obs = self._motion(res.obs)
        rewards = res.reward.astype(np.float32)
        self._ep_return += res.reward
        self._ep_length += 1
        self.last_terms = res.terms
        n = self.n_robots
        dones = np.repeat(res.truncated, n)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if res.final_obs is not None:
            ended = np.flatnonzero(dones)
            final = self.transform(res.final_obs[ended])
            t = round(time.time() - self._t0, 6)
            for k, i in enumerate(ended.tolist()):
                infos[i] = {"terminal_observation": final[k], "TimeLimit.truncated": True,
                            "episode": {"r": float(self._ep_return[i]),
                                        "l": int(self._ep_length[i]), "t": t}}
            self._ep_return[ended] = 0.0
            self._ep_length[ended] = 0
        return obs, rewards, dones, infos

    def close(self) -> None:
        """Nothing to release (arrays only)."""

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        if attr_name == "render_mode":
            return [None for _ in self._get_indices(indices)]
        value = getattr(self.sim, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.sim, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None,
                   **method_kwargs) -> list[Any]:
        result = getattr(self.sim, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self):
        raise NotImplementedError("BatchedCurveVecEnv does not render; use CurveVecEnv")

    def _motion(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """`self.transform(obs)` (the same float32 operations) without numpy's temporaries."""
        out = np.empty((obs.shape[0], self.transform.size), dtype=np.float32)
        _gather_scaled(obs, self._idx, self._scale, out)
        out[:, -1] = np.tanh(obs[:, self._d] / FINE_DISTANCE)
        return out

    @property
    def active(self) -> NDArray[np.bool_]:
        """(num_envs,) every index always holds a robot."""
        return np.ones(self.num_envs, dtype=bool)


@numba.njit(cache=True)
def _gather_scaled(obs, idx, scale, out):  # pragma: no cover
    """out[:, k] = obs[:, idx[k]] * scale[k] in float32, as ObsTransform's fancy indexing."""
    for r in range(obs.shape[0]):
        for k in range(idx.shape[0]):
            out[r, k] = obs[r, idx[k]] * scale[k]
