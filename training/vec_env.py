"""Stable-Baselines3 adapters for the closed-curve parallel env (parameter sharing).

Two paths lead from `curve_env.parallel_env` to an SB3 `VecEnv`:

`CurveVecEnv` (robots may join and leave)
-----------------------------------------
One SB3 "env" index per robot *slot*: each env copy has `max_robots` slots and slot i is always
agent `robot_i` (the env never reuses a name within an episode), so `num_envs = n_envs *
max_robots` and one policy is shared by every robot. SB3 sees a steady stream on every index:

| event on slot i (one control step) | obs returned | reward | done | info |
|---|---|---|---|---|
| robot alive before and after | its observation | its reward | False | the env's info (`reward_<term>`, ...), `active` |
| robot leaves (termination) | zeros (slot now empty) | its reward | True | `terminal_observation` = its last observation, `episode` |
| time limit (all robots) | first observation of the next episode (or zeros) | its reward | True | `terminal_observation`, `TimeLimit.truncated=True`, `episode` |
| slot stays empty | zeros | 0 | False | `active=False` |
| a robot joins an empty slot | the joiner's first observation | 0 | True | `terminal_observation` = zeros (ends the empty stretch) |

So an empty slot is masked as a zero observation with zero reward; its stretch ends (done) when a
robot joins or the episode ends, so no return ever leaks between a slot's robots. The value
function learns V(0) = 0 for the zero observation, which is consistent with those rewards; the
policy's actions on empty slots are discarded. A leaver's episode is terminated (no bootstrap,
as the env's `termination` says) unless `leave_as_truncation=True`, which bootstraps it like a
time limit (the robot cannot influence when it is taken away). An env copy resets when its
episode truncates or when no robot is left (the PettingZoo convention), with seeds
`seed + copy index` at the first reset and the copies' own generators afterwards.

Actions: by default the policy drives the motion only (`Box(-1, 1, (2,))`); the admission
protocol's communication part (indices 2..8) comes from a *comms source*, the reference policy
(`baselines.ReferencePolicy`) by default. `learn_comms=True` gives the policy the full `Box(9)`.
`residual=True` adds `residual_scale` times the policy's motion output to the reference's
motion command (clipped to [-1, 1]).

Observations: `obs_mode="full"` passes the env's observation unchanged; `obs_mode="motion"`
(the default for training) keeps only what motion needs (own motion, target curve geometry,
ring gaps, neighbours' relative positions and velocities, admitted flag), drops integer UIDs and
the inbox, scales each element by the env layout's `ObsLayout.scale` (lengths by
`curve_env.spaces.LENGTH_SCALE`, speeds by the robot's top speed) so inputs are O(1), and appends tanh(curve distance / `FINE_DISTANCE`) for millimetre resolution near the curve. `ObsTransform` does this and is rebuilt from the saved config at evaluation.

`supersuit_vec_env` (fixed robot sets)
--------------------------------------
SuperSuit's `pettingzoo_env_to_vec_env_v1` + `concat_vec_envs_v1`, for configs without a
schedule (the agent set never changes) and the env's own `Box(9)` action. SuperSuit 3.11.0's
`SB3VecEnvWrapper` folds truncations into `dones` without setting `TimeLimit.truncated`, so SB3
would treat the time limit as a terminal state and never bootstrap it (PettingZoo issue #1126,
cleanrl PR #408); it also ignores the seeds SB3 passes through `VecEnv.seed`. `SuperSuitSB3VecEnv`
below is that wrapper with both fixed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable

import gymnasium
import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv

import curve_env
from curve_env.config import EnvConfig
from curve_env.spaces import ACTION_DIM, FINE_DISTANCE, MOTION, ObsLayout

OBS_MODES = ("full", "motion")
COMMS_SOURCES = ("reference", "none")
MOTION_FIELDS = ("velocity", "angular_velocity", "curve_distance", "curve_point", "curve_tangent",
                 "curve_curvature", "desired_speed", "spacing", "ring_gap", "preview")
"""fields `obs_mode="motion"` keeps whole, then per neighbour slot MOTION_NEIGHBOUR and the
admitted flag of `status`"""
MOTION_NEIGHBOUR = (0, 1, 2, 3, 4, 7)
"""neighbour slot fields kept: present, rel x, rel y, rel vx, rel vy, admitted"""


# --------------------------------------------------------------------- observation transform
@dataclass(frozen=True)
class ObsTransform:
    """Maps the env's raw (n, D) observations to what the policy sees (n, D').

    "motion": `obs[..., index] * scale` (the env layout's own `ObsLayout.scale`), then
    tanh(curve distance / FINE_DISTANCE) appended; "full": the observation as is."""

    layout: ObsLayout
    mode: str

    def __post_init__(self) -> None:
        if self.mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {self.mode!r}")
        idx, scale, lo, hi = self._plan()
        object.__setattr__(self, "_idx", idx)
        object.__setattr__(self, "_scale", scale)
        object.__setattr__(self, "_low", lo)
        object.__setattr__(self, "_high", hi)

    @classmethod
    def for_env(cls, env, mode: str) -> ObsTransform:
        if env.cfg.obs_mode != "raw":
            raise ValueError("the training adapters transform raw observations: the env's "
                             f"obs_mode must be 'raw', got {env.cfg.obs_mode!r}")
        return cls(env.layout, mode)

    def _plan(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        lay = self.layout
        if self.mode == "full":
            idx = np.arange(lay.size)
            return idx, np.ones(lay.size, dtype=np.float32), lay.low.copy(), lay.high.copy()
        idx = [i for name in MOTION_FIELDS for i in range(lay[name].start, lay[name].stop)]
        nb = lay["neighbours"].start
        idx += [nb + 8 * k + off for k in range(lay.n_neighbours) for off in MOTION_NEIGHBOUR]
        idx.append(lay["status"].start)  # admitted flag
        idx_a = np.asarray(idx, dtype=np.int64)
        scale_a = lay.scale[idx_a]
        a, b = lay.low[idx_a] * scale_a, lay.high[idx_a] * scale_a
        lo = np.append(np.minimum(a, b), -1.0).astype(np.float32)
        hi = np.append(np.maximum(a, b), 1.0).astype(np.float32)
        return idx_a, scale_a, lo, hi

    def describe(self) -> dict[str, Any]:
        """The transform as JSON-able data: what it selects and scales (for config.json and
        exported policies)."""
        names = self.layout.element_names()
        out: dict[str, Any] = {"mode": self.mode, "input_dim": self.layout.size,
                               "output_dim": self.size, "index": self._idx.tolist(),
                               "fields": [names[i] for i in self._idx.tolist()],
                               "scale": self._scale.tolist()}
        if self.mode == "motion":
            out["appended"] = {"formula": "tanh(obs[index] / fine_distance)",
                               "index": self.layout["curve_distance"].start,
                               "fine_distance": FINE_DISTANCE}
        return out

    @property
    def size(self) -> int:
        return int(self._low.size)

    def space(self) -> gymnasium.spaces.Box:
        return gymnasium.spaces.Box(self._low, self._high, dtype=np.float32)

    def __call__(self, obs: NDArray) -> NDArray[np.float32]:
        """(n, D) or (D,) env observations -> (n, D') or (D',) policy inputs."""
        obs = np.asarray(obs, dtype=np.float32)
        out = obs[..., self._idx] * self._scale
        if self.mode == "motion":
            d = obs[..., self.layout["curve_distance"].start]
            out = np.concatenate((out, np.tanh(d / FINE_DISTANCE)[..., None]), axis=-1)
        return out.astype(np.float32)

    def zeros(self) -> NDArray[np.float32]:
        return np.zeros(self.size, dtype=np.float32)


# --------------------------------------------------------------------------- comms sources
class SilentComms:
    """A comms source that never sends a message and never chooses a curve (no admissions),
    for the parallel env (agent dicts) or the batched env ((B, S, D) -> (B, S, 9))."""

    def __init__(self, env) -> None:
        self.env = env
        self._silent = env.codec.encode((0.0, 0.0))

    def reset(self) -> None:
        """Nothing to forget."""

    def __call__(self, obs: dict[str, NDArray] | NDArray) -> dict[str, NDArray] | NDArray:
        if not isinstance(obs, dict):
            return np.broadcast_to(self._silent, np.shape(obs)[:-1] + (ACTION_DIM,)).copy()
        return {a: self._silent.copy() for a in obs}


def make_comms(env, source: str, preset: str = "epuck"):
    """The object that supplies full 9-dim actions (motion + messages) for `env`.

    "reference": `baselines.ReferencePolicy(env, preset=preset)`; "none": `SilentComms`.
    """
    if source == "reference":
        try:
            from baselines import ReferencePolicy
        except ImportError as err:
            raise ValueError(
                "comms='reference' needs baselines.ReferencePolicy, which is not importable "
                f"({err}); use comms='none' or learn_comms=True"
            ) from None
        return ReferencePolicy(env, preset=preset)
    if source == "none":
        return SilentComms(env)
    raise ValueError(f"comms must be one of {COMMS_SOURCES}, got {source!r}")


@dataclass(frozen=True)
class AdapterOptions:
    """How the policy's action and observation map onto the env (saved with every run)."""

    learn_comms: bool = False
    """the policy outputs the full Box(9) action, messages included"""
    residual: bool = False
    """the policy's motion output is added to the reference's motion command"""
    residual_scale: float = 0.5
    """factor on the policy's motion output in residual mode"""
    obs_mode: str = "motion"
    """'full' (env observation as is) or 'motion' (subset, scaled)"""
    comms: str = "reference"
    """source of the communication part (and of the residual's base): 'reference' or 'none'"""
    reference_preset: str = "epuck"
    """preset passed to baselines.ReferencePolicy"""
    leave_as_truncation: bool = False
    """bootstrap a leaver's last step like a time limit instead of treating it as terminal"""

    def validate(self) -> None:
        if self.obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {self.obs_mode!r}")
        if self.comms not in COMMS_SOURCES:
            raise ValueError(f"comms must be one of {COMMS_SOURCES}, got {self.comms!r}")
        if self.learn_comms and self.obs_mode != "full":
            raise ValueError("learn_comms needs obs_mode='full': the 'motion' view drops the "
                             "inbox and the UIDs the admission protocol is made of")
        if not (np.isfinite(self.residual_scale) and self.residual_scale > 0):
            raise ValueError(f"residual_scale must be > 0, got {self.residual_scale!r}")

    @property
    def action_dim(self) -> int:
        return ACTION_DIM if self.learn_comms else 2

    @property
    def needs_base(self) -> bool:
        """Whether each step needs the comms source's actions."""
        return self.residual or not self.learn_comms


def compose_actions(opts: AdapterOptions, learned: NDArray, base: NDArray | None) -> NDArray:
    """Full (n, 9) env actions from the policy's (n, A) output and the base (n, 9) actions."""
    learned = np.clip(np.asarray(learned, dtype=np.float64), -1.0, 1.0)
    if opts.learn_comms and not opts.residual:
        return learned
    out = np.array(base if not opts.learn_comms else learned, dtype=np.float64)
    if opts.residual:
        out[:, MOTION] = base[:, MOTION] + opts.residual_scale * learned[:, MOTION]
    else:
        out[:, MOTION] = learned[:, MOTION]
    return np.clip(out, -1.0, 1.0)


# ------------------------------------------------------------------------------ VecEnv
class CurveVecEnv(VecEnv):
    """`n_envs` copies of the parallel env as one SB3 VecEnv, one index per robot slot.

    See the module docstring for how joins, leaves, empty slots and time limits map onto SB3.
    `env_config` holds `curve_env.config.EnvConfig` keys.
    """

    def __init__(self, env_config: dict[str, Any], n_envs: int = 1, seed: int | None = 0,
                 options: AdapterOptions | None = None,
                 comms_factory: Callable[[Any], Any] | None = None) -> None:
        if not isinstance(n_envs, int) or n_envs < 1:
            raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
        self.options = options or AdapterOptions()
        self.options.validate()
        self.env_config = dict(env_config)
        EnvConfig.from_kwargs(**self.env_config)  # fail early on a bad config
        self.envs = [curve_env.parallel_env(**self.env_config) for _ in range(n_envs)]
        first = self.envs[0]
        self.n_copies = n_envs
        self.n_slots = len(first.possible_agents)
        if self.n_slots < 1:
            raise ValueError("the env config allows no robot (max_robots = 0)")
        self.transform = ObsTransform.for_env(first, self.options.obs_mode)
        factory = comms_factory or (lambda e: make_comms(e, self.options.comms,
                                                        self.options.reference_preset))
        self.comms = [factory(e) if self.options.needs_base else None for e in self.envs]
        act_space = gymnasium.spaces.Box(-1.0, 1.0, shape=(self.options.action_dim,), dtype=np.float32)
        super().__init__(n_envs * self.n_slots, self.transform.space(), act_space)
        self.render_mode = first.render_mode
        self._base_seed = seed
        self._raw: list[dict[str, NDArray]] = [{} for _ in range(n_envs)]
        self._obs = np.zeros((self.num_envs, self.transform.size), dtype=np.float32)
        self._active = np.zeros(self.num_envs, dtype=bool)
        self._ep_return = np.zeros(self.num_envs)
        self._ep_length = np.zeros(self.num_envs, dtype=np.int64)
        self._t0 = time.time()
        self._actions: NDArray | None = None
        self._seeded = False
        self.episodes_started = 0

    # --------------------------------------------------------------- SB3 VecEnv API
    def reset(self) -> NDArray[np.float32]:
        for e in range(self.n_copies):
            seed = self._seeds[e * self.n_slots]
            if seed is None and self._base_seed is not None and not self._seeded:
                seed = self._base_seed + e
            self._reset_copy(e, seed)
        self._seeded = True
        self._reset_seeds()
        self._reset_options()
        return self._obs.copy()

    def step_async(self, actions: NDArray) -> None:
        self._actions = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1)

    def step_wait(self):
        if self._actions is None:
            raise ValueError("step_async() must come before step_wait()")
        S = self.n_slots
        obs_out = np.zeros_like(self._obs)
        rewards = np.zeros(self.num_envs, dtype=np.float32)
        dones = np.zeros(self.num_envs, dtype=bool)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for e, env in enumerate(self.envs):
            base_i = e * S
            acting = list(env.agents)
            act = self._env_actions(e, acting, self._actions[base_i:base_i + S])
            obs, rew, term, trunc, info = env.step(act)
            alive_after = set(env.agents)
            episode_over = not env.agents
            slots_seen = {env._slot_of[a]: a for a in obs}
            rows = {a: r for r, a in enumerate(obs)}
            mapped = self.transform(np.stack(list(obs.values()))) if obs else None
            for s in range(S):
                i = base_i + s
                name = slots_seen.get(s)
                was_active = self._active[i]
                inf = infos[i]
                if name is None:  # empty before and after (or nothing reported)
                    inf["active"] = False
                    if episode_over:
                        dones[i] = True
                        inf["terminal_observation"] = self.transform.zeros()
                        inf["TimeLimit.truncated"] = True
                    continue
                o = mapped[rows[name]]
                if not was_active:  # a joiner ends the empty stretch of its slot
                    dones[i] = True
                    inf["terminal_observation"] = self.transform.zeros()
                    inf["TimeLimit.truncated"] = False
                    inf["joined"] = True
                    inf["active"] = True
                    self._active[i] = name in alive_after
                    self._ep_return[i] = 0.0
                    self._ep_length[i] = 0
                    obs_out[i] = o if self._active[i] else 0.0
                    continue
                r = float(rew.get(name, 0.0))
                rewards[i] = r
                self._ep_return[i] += r
                self._ep_length[i] += 1
                inf["active"] = True
                agent_info = info.get(name)
                if agent_info and not agent_info["left"]:  # a departure row did not act
                    inf.update(agent_info)
                ended = bool(term.get(name, False) or trunc.get(name, False)) or episode_over
                if ended:
                    dones[i] = True
                    inf["terminal_observation"] = o.copy()
                    truncated = bool(trunc.get(name, False)) or (episode_over and not term.get(name, False))
                    if term.get(name, False) and self.options.leave_as_truncation:
                        truncated = True
                    inf["TimeLimit.truncated"] = truncated
                    inf["episode"] = {"r": float(self._ep_return[i]), "l": int(self._ep_length[i]),
                                      "t": round(time.time() - self._t0, 6)}
                    self._active[i] = False
                    obs_out[i] = 0.0
                else:
                    obs_out[i] = o
            self._raw[e] = {a: obs[a] for a in env.agents}
            if episode_over:
                self._reset_copy(e, None)
                obs_out[base_i:base_i + S] = self._obs[base_i:base_i + S]
        self._obs = obs_out
        self._actions = None
        return obs_out.copy(), rewards, dones, infos

    def close(self) -> None:
        for env in self.envs:
            env.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.envs[i // self.n_slots], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for c in sorted({i // self.n_slots for i in self._get_indices(indices)}):
            setattr(self.envs[c], attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        return [getattr(self.envs[i // self.n_slots], method_name)(*method_args, **method_kwargs)
                for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self):
        return [self.envs[i // self.n_slots].render() for i in range(self.num_envs)]

    # ------------------------------------------------------------------ helpers
    @property
    def active(self) -> NDArray[np.bool_]:
        """(num_envs,) which slots hold a robot right now."""
        return self._active.copy()

    def _reset_copy(self, e: int, seed: int | None) -> None:
        env = self.envs[e]
        obs, _ = env.reset(seed=seed)
        if self.comms[e] is not None:
            self.comms[e].reset()
        self.episodes_started += 1
        S = self.n_slots
        block = np.zeros((S, self.transform.size), dtype=np.float32)
        act = np.zeros(S, dtype=bool)
        if obs:
            mapped = self.transform(np.stack(list(obs.values())))
            for r, a in enumerate(obs):
                block[env._slot_of[a]] = mapped[r]
                act[env._slot_of[a]] = True
        self._obs[e * S:(e + 1) * S] = block
        self._active[e * S:(e + 1) * S] = act
        self._ep_return[e * S:(e + 1) * S] = 0.0
        self._ep_length[e * S:(e + 1) * S] = 0
        self._raw[e] = dict(obs)

    def _env_actions(self, e: int, acting: list[str], learned_block: NDArray) -> dict[str, NDArray]:
        if not acting:
            return {}
        env = self.envs[e]
        slots = [env._slot_of[a] for a in acting]
        learned = learned_block[slots]
        base = None
        if self.comms[e] is not None:
            raw = self._raw[e]
            ref = self.comms[e]({a: raw[a] for a in acting if a in raw})
            base = np.stack([np.asarray(ref[a], dtype=np.float64) for a in acting])
        full = compose_actions(self.options, learned, base).astype(np.float32)
        return {a: full[r] for r, a in enumerate(acting)}


# --------------------------------------------------------------------------- SuperSuit
def supersuit_vec_env(env_config: dict[str, Any], n_envs: int = 1, seed: int | None = 0) -> VecEnv:
    """SuperSuit's vec env (Box(9) actions, full observations) for a fixed robot set.

    Raises ValueError for a config with a schedule or with max_robots > n_robots (SuperSuit's
    `MarkovVectorEnv` needs every possible agent alive all episode).
    """
    import supersuit as ss

    cfg = EnvConfig.from_kwargs(**env_config)
    if cfg.schedule or cfg.max_robots != cfg.n_robots:
        raise ValueError(
            "the SuperSuit path needs a fixed robot set (no schedule, max_robots == n_robots); "
            "use CurveVecEnv for joins and leaves"
        )
    par = curve_env.parallel_env(**env_config)
    vec = ss.pettingzoo_env_to_vec_env_v1(par)
    vec = ss.concat_vec_envs_v1(vec, n_envs, num_cpus=0, base_class="gymnasium")
    out = SuperSuitSB3VecEnv(vec)
    if seed is not None:
        out.seed(seed)
    return out


class SuperSuitSB3VecEnv(VecEnv):
    """SuperSuit's SB3 wrapper with `TimeLimit.truncated` set and SB3's seeds honoured."""

    def __init__(self, venv) -> None:
        self.venv = venv
        super().__init__(venv.num_envs, venv.observation_space, venv.action_space)
        self.render_mode = venv.render_mode
        self._actions = None

    def reset(self):
        seed = self._seeds[0]
        obs, self.reset_infos = self.venv.reset(seed=seed)
        self._reset_seeds()
        return obs

    def step_async(self, actions) -> None:
        self._actions = actions

    def step_wait(self):
        obs, rewards, terms, truncs, infos = self.venv.step(self._actions)
        terms = np.asarray(terms, dtype=bool)
        truncs = np.asarray(truncs, dtype=bool)
        dones = terms | truncs
        for i in np.flatnonzero(dones):
            infos[i]["TimeLimit.truncated"] = bool(truncs[i] and not terms[i])
        return obs, np.asarray(rewards, dtype=np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name, indices=None):
        return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name, value, indices=None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [getattr(self.venv, method_name)(*args, **kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._get_indices(indices)]
