"""Stable-Baselines3 VecEnv over `curve_env.batched_env`: B arenas of the whole task stepped together.

`BatchedCurveVecEnv(env_config, n_arenas=B)` is `CurveVecEnv(env_config, n_envs=B)` with the B
env copies replaced by the B arenas of one `curve_env.batched_env(B, **env_config)`: one SB3
index per (arena, slot), `num_envs = B * S` with S = max_robots, index = arena * S + slot, one
policy shared by every robot. Everything the policy sees and is paid is `CurveVecEnv`'s:

* observations: `ObsTransform` of the env's raw rows (`AdapterOptions.obs_mode`, "motion" by
  default), zeros for an empty slot;
* actions: the policy's `Box(-1, 1, (2,))` motion, the admission protocol's message part
  (indices 2..8) from the comms source (`baselines.ReferencePolicy` on the batched env by
  default: one compiled call for every arena), or the full `Box(9)` with `learn_comms`, or a
  residual on the reference's motion (`training.vec_env.compose_actions`);
* rewards, dones and infos per index as `CurveVecEnv`'s table says: an alive robot gets its
  reward and the env's info keys (`reward_<term>`, and with `infos="full"` u, distance, ...,
  `left`) with `active=True`; a leaver's done is a termination (`leave_as_truncation`
  bootstraps it) with its last observation as `terminal_observation`; the time limit ends every
  robot with `TimeLimit.truncated=True`; when an arena ends (its robots all left, or the time
  limit) its empty slots' stretches end too (done, `terminal_observation` zeros,
  `TimeLimit.truncated=True`); an empty slot gives zeros, reward 0, `active=False`;
  a joiner ends the empty stretch of its slot (done, `terminal_observation` zeros, `joined`);
  every robot's end carries `episode` = {r, l, t} as SB3's Monitor writes it.

So a policy trained on one is evaluated on the other as it is. Arena b's first episode is
seeded `seed + b` (after `VecEnv.seed(s)`: s + b S, index b S's seed), as `CurveVecEnv`'s copy
b. Each arena ends its episode when that copy does (its robots have all left, or
`max_cycles`) and starts the next one at once, by itself, continuing its own generator as the
copy's `reset()` without a seed does (and so does a `reset()` SB3 gives no seeds, after the
first). With the same actions, arena b is copy b over every episode, observation for
observation, reward for reward and info for info (tests/test_batched_vec_env.py).

How it differs from `CurveVecEnv`
---------------------------------
* physics: `"disc"` (the numba disc solver) unless `env_config` names `physics`;
* a config with n_robots = 0: an arena that starts empty waits for the schedule's joiners,
  where a `CurveVecEnv` copy with no robot ends its episode at every step;
* no rendering, no `add_robots` / `remove_robots`.

`get_attr`, `set_attr` and `env_method` reach the one batched env (`self.env`) for every index.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from itertools import repeat
from typing import Any

import gymnasium
import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv

import curve_env
from curve_env.spaces import ACTION_DIM
from training.vec_env import AdapterOptions, ObsTransform, compose_actions, make_comms

DEFAULT_PHYSICS = "disc"
"""the physics backend of batched training when the config names none"""


@dataclass
class SlotStep:
    """One `BatchedCurveVecEnv` step as arrays over its N = B S indices (not frozen: one per
    step, nothing writes to it). What `step_wait` returns, with the per-index infos still
    arrays."""

    obs: NDArray[np.float32]  # (N, D') the policy's next observations, zeros where empty
    rewards: NDArray[np.float32]  # (N,) 0 where no robot acted
    acted: NDArray[np.bool_]  # (N,) a robot acted (it has the env's info keys)
    finished: NDArray[np.bool_]  # (N,) a robot's episode ended (it has `episode`)
    joined: NDArray[np.bool_]  # (N,) a joiner ended its slot's empty stretch
    empty_end: NDArray[np.bool_]  # (N,) an ended arena's empty slot
    truncated: NDArray[np.bool_]  # (N,) `TimeLimit.truncated` where a stretch ended
    terminal: NDArray[np.float32]  # (N, D') `terminal_observation`: the last one where
    # finished, zeros elsewhere
    episode_return: NDArray[np.float64]  # (N,) the stretch's return so far, this step's in
    episode_length: NDArray[np.int64]  # (N,) its length [control steps]
    env_infos: dict[str, NDArray]  # the batched env's infos, (B, S) per-robot keys

    @property
    def dones(self) -> NDArray[np.bool_]:
        """(N,) a stretch ended at this step: a robot finished, a joiner came, an arena ended."""
        return self.finished | self.joined | self.empty_end


class BatchedCurveVecEnv(VecEnv):
    """B arenas x S robot slots as one SB3 VecEnv of B S indices (see the module docstring).

    Arguments:
        env_config: `curve_env.config.EnvConfig` keys (obs_mode must be "raw", the default);
            physics defaults to `DEFAULT_PHYSICS`.
        n_arenas: B >= 1.
        seed: arena b's first episode is seeded `seed + b` (None: fresh entropy); later
            episodes continue the arena's generator.
        options: `AdapterOptions` (motion action, motion observation, reference comms).
        comms_factory: builds the comms source from the batched env (default
            `training.vec_env.make_comms`); it maps (B, S, D) observations to (B, S, 9) actions.
    """

    def __init__(self, env_config: dict[str, Any] | None = None, n_arenas: int = 1,
                 seed: int | None = 0, options: AdapterOptions | None = None,
                 comms_factory: Callable[[Any], Any] | None = None) -> None:
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))
                                 or seed < 0):
            raise ValueError(f"seed must be None or an integer >= 0, got {seed!r}")
        self.options = options or AdapterOptions()
        self.options.validate()
        config = {"physics": DEFAULT_PHYSICS, **(env_config or {})}
        self.env_config = config
        self.env = curve_env.batched_env(n_arenas, **config)
        self.n_arenas, self.n_slots = self.env.n_arenas, self.env.n_slots
        self.transform = ObsTransform.for_env(self.env, self.options.obs_mode)
        factory = comms_factory or (lambda e: make_comms(e, self.options.comms,
                                                        self.options.reference_preset))
        self.comms = factory(self.env) if self.options.needs_base else None
        act_space = gymnasium.spaces.Box(-1.0, 1.0, shape=(self.options.action_dim,),
                                         dtype=np.float32)
        super().__init__(self.n_arenas * self.n_slots, self.transform.space(), act_space)
        self._base_seed = None if seed is None else int(seed)
        self._seeded = False
        self._raw: NDArray[np.float32] | None = None  # (B, S, D) the env's last observations
        self._active = np.zeros(self.num_envs, dtype=bool)
        self._ep_return = np.zeros(self.num_envs)
        self._ep_length = np.zeros(self.num_envs, dtype=np.int64)
        self._t0 = time.time()
        self._actions: NDArray | None = None
        self._info_keys = ("active", *self.env.info_keys)

    # --------------------------------------------------------------- SB3 VecEnv API
    def reset(self) -> NDArray[np.float32]:
        S = self.n_slots
        seeds = [self._seeds[b * S] for b in range(self.n_arenas)]
        if not self._seeded and self._base_seed is not None:
            seeds = [self._base_seed + b if s is None else s for b, s in enumerate(seeds)]
        self._seeded = True  # from now on an arena without a seed continues its generator
        raw, _ = self.env.reset(options={"arena_seeds": seeds})
        if self.comms is not None:
            self.comms.reset()
        self._reset_seeds()
        self._reset_options()
        self._raw = raw
        self._active = self.env.alive.reshape(-1).copy()
        self._ep_return[:] = 0.0
        self._ep_length[:] = 0
        return self._policy_obs(raw, self._active)

    def step_async(self, actions: NDArray) -> None:
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"actions must be a numeric array: {err}") from None
        if a.shape != (self.num_envs, self.options.action_dim):
            raise ValueError(f"actions must have shape ({self.num_envs}, "
                             f"{self.options.action_dim}), got {a.shape}")
        self._actions = a

    def step_wait(self):
        out = self.step_arrays()
        infos = self._infos(out.acted, out.env_infos)
        t = round(time.time() - self._t0, 6)
        for i in np.flatnonzero(out.finished).tolist():
            infos[i]["terminal_observation"] = out.terminal[i].copy()
            infos[i]["TimeLimit.truncated"] = bool(out.truncated[i])
            infos[i]["episode"] = {"r": float(out.episode_return[i]),
                                   "l": int(out.episode_length[i]), "t": t}
        for i in np.flatnonzero(out.joined).tolist():
            infos[i] = {"terminal_observation": self.transform.zeros(),
                        "TimeLimit.truncated": False, "joined": True, "active": True}
        for i in np.flatnonzero(out.empty_end).tolist():
            infos[i]["terminal_observation"] = self.transform.zeros()
            infos[i]["TimeLimit.truncated"] = True
        return out.obs, out.rewards, out.dones, infos

    def step_arrays(self) -> SlotStep:
        """`step_wait` with its infos as arrays over the indices (`SlotStep`): what the SB3
        infos and the RLlib vector env's infos are both made of."""
        if self._actions is None or self._raw is None:
            raise ValueError("reset() and step_async() must come before step_wait()")
        B, S, N = self.n_arenas, self.n_slots, self.num_envs
        base = None
        if self.comms is not None:
            base = np.asarray(self.comms(self._raw), dtype=np.float64).reshape(N, ACTION_DIM)
        full = compose_actions(self.options, self._actions, base).astype(np.float32)
        self._actions = None
        acted = self.env.alive.reshape(-1).copy()
        raw, rew, term, trunc, env_infos = self.env.step(full.reshape(B, S, ACTION_DIM))
        term, trunc = term.reshape(-1), trunc.reshape(-1)
        ended = np.repeat(env_infos["ended"], S)
        alive = env_infos["alive"].reshape(-1)  # the next episode's where an arena ended
        last = env_infos["final_obs"] if ended.any() else raw  # this step's observations
        mapped = self.transform(last.reshape(N, -1))
        finished = acted & (term | trunc)
        joined = ~acted & (term | trunc | (alive & ~ended))
        empty_end = ended & ~acted & ~joined

        rewards = np.where(acted, rew.reshape(-1), 0.0)
        self._ep_return += rewards
        self._ep_length += acted
        episode_return, episode_length = self._ep_return.copy(), self._ep_length.copy()
        obs = np.where((acted & ~finished | joined & alive & ~ended)[:, None], mapped, 0.0)
        obs = obs.astype(np.float32)
        terminal = np.where(finished[:, None], mapped, np.float32(0.0)).astype(np.float32)
        truncated = np.where(finished, trunc | (self.options.leave_as_truncation & term),
                             empty_end)
        restart = finished | joined | ended
        self._ep_return[restart] = 0.0
        self._ep_length[restart] = 0
        if ended.any():  # the arenas' next episodes begin: their first observations
            first = self.transform(raw.reshape(N, -1)[ended])
            first[~alive[ended]] = 0.0
            obs[ended] = first
        self._raw = raw
        self._active = alive.copy()
        return SlotStep(obs=obs, rewards=rewards.astype(np.float32),
                        acted=acted, finished=finished,
                        joined=joined, empty_end=empty_end, truncated=truncated,
                        terminal=terminal, episode_return=episode_return,
                        episode_length=episode_length, env_infos=env_infos)

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        value = None if attr_name == "render_mode" else getattr(self.env, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None,
                   **method_kwargs) -> list[Any]:
        result = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self):
        raise NotImplementedError("BatchedCurveVecEnv does not render; use CurveVecEnv")

    # ------------------------------------------------------------------ helpers
    @property
    def active(self) -> NDArray[np.bool_]:
        """(num_envs,) which slots hold a robot right now."""
        return self._active.copy()

    def _policy_obs(self, raw: NDArray[np.float32], alive: NDArray[np.bool_]) -> NDArray[np.float32]:
        """(num_envs, D') policy inputs of the env's (B, S, D) observations, zeros where no
        robot is `alive` (num_envs,)."""
        out = self.transform(raw.reshape(self.num_envs, -1))
        out[~alive] = 0.0
        return out

    def _infos(self, acted: NDArray[np.bool_], env_infos: dict) -> list[dict[str, Any]]:
        """Per index: `active` and, for the robots that acted, the env's info keys."""
        rows = np.flatnonzero(acted)
        cols = [repeat(True, rows.size)] + [env_infos[k].reshape(-1)[rows].tolist()
                                            for k in self.env.info_keys]
        acting = list(map(dict, map(zip, repeat(self._info_keys), zip(*cols))))
        if rows.size == self.num_envs:
            return acting
        out: list[dict[str, Any]] = [{"active": False} for _ in range(self.num_envs)]
        for i, info in zip(rows.tolist(), acting):
            out[i] = info
        return out
