"""RLlib adapter: curve_env as a multi-agent env that knows joiners, the batched env as a vector
env, and a checkpoint as a policy.

RLlib's stock `ParallelPettingZooEnv` builds its spaces and `possible_agents` from the agents
present at the first reset, so a robot that joins mid-episode (schedule or `add_robots`) has no
space and the env runner fails on it. `JoinerParallelPettingZooEnv` builds them from the
PettingZoo env's `possible_agents`, keeps `agents` in step with the env, and ends the episode
(`__all__`) exactly when the env has no robot left.

`AdaptedParallelEnv` applies the SB3 scripts' `training.vec_env.AdapterOptions` (observation
subset, motion-only actions, messages from the reference policy, residual) as a parallel env,
so the same YAML config poses the same learning problem to both engines.

    from ray.tune.registry import register_env
    from training.rllib_env import ENV_NAME, make_env
    register_env(ENV_NAME, make_env)   # env_config: EnvConfig keys (+ "adapter": AdapterOptions keys)

The batched env on RLlib: `BatchedRLlibVectorEnv`
-------------------------------------------------
`BatchedRLlibVectorEnv` puts B arenas of `curve_env.batched_env` behind one gymnasium
`VectorEnv` of B x S sub-envs, one per (arena, slot), index = arena * S + slot, S = max_robots:
RLlib's single-agent `SingleAgentEnvRunner` samples it with one module shared by every robot
(parameter sharing), as `training.batched_vec_env.BatchedCurveVecEnv` does for SB3, and it is
that VecEnv underneath: the observations, actions (`AdapterOptions`: motion only + reference
messages, residual, learn_comms), rewards, info terms, empty slots, joiners and leavers of every
index are `BatchedCurveVecEnv`'s (and so `CurveVecEnv`'s and the single env's).

    register_env(BATCHED_ENV_NAME, make_batched_env)
    PPOConfig().environment(BATCHED_ENV_NAME, env_config={..., "adapter": {...}, "n_arenas": B})
        .env_runners(num_envs_per_env_runner=B * S, gym_env_vectorize_mode="vector_entry_point")

Why this and not a vectorised multi-agent env: in Ray 2.60 `MultiAgentEnvRunner.make_env`
always builds a `SyncVectorMultiAgentEnv` that steps `num_envs_per_env_runner` separate
`MultiAgentEnv`s one after the other; there is no vector entry point for multi-agent envs, so a
batched one would need a custom `EnvRunner` over `VectorMultiAgentEnv`, whose contract RLlib
still marks unfinished. The single-agent runner takes a ready `gymnasium.vector.VectorEnv`
(`gym_env_vectorize_mode="vector_entry_point"`), its documented path for envs that batch
themselves, and one sub-env per robot slot is how the batched SB3 front end already shares one
policy. The price is RLlib's, below.

Autoreset. RLlib's runners use gymnasium's NEXT_STEP autoreset: the step that ends a sub-env's
episode returns its last observation with terminated/truncated, and the next step is a *reset
step* whose action RLlib discards and whose observation starts the next episode. The batched env
restarts an arena at the very step its episode ends and cannot leave an arena out of a step, so:

* a sub-env's ending step returns its last observation (`terminal_observation` of the VecEnv),
  its reward, and terminated (a leaver, unless `leave_as_truncation`; the end of an empty
  stretch when a robot joins) or truncated (the time limit; an ended arena's empty slots);
* at its reset step the robot in that slot (a joiner, or the new episode's robot after an arena
  restarted) is driven by the *filler* action, the policy output 0 through
  `training.vec_env.compose_actions` (motion only: standing still for one control step while
  the reference sends its messages; residual: the reference's action), its reward is not
  reported (0), and the observation after it starts the RLlib episode. An empty slot's reset
  step costs nothing. So each arena episode after the first and each joiner lose their first
  control step to the filler: with `max_cycles` 600, 1 step in 600.

Empty slots are sub-envs too, as in the SB3 VecEnv: zero observations, reward 0, episodes of
their own that RLlib counts in `episode_return_mean` and `num_episodes`; `robot_returns` (the
robots' episode returns as RLlib saw them), `robot_steps` (robot steps sampled, fillers not
counted) and `env_steps` (batched steps) are counted by the env for `training.rllib_train`.
Seeds: `reset(seed=s)` gives arena b the seed s + b S (SB3's `VecEnv.seed(s)`, index b S's
seed); RLlib passes its runner's seed (`debugging(seed)` + worker index) on its first reset
(and again when it samples whole episodes, `sample(num_episodes=...)`), so the episodes
between continue the arenas' generators. Physics is "disc" unless the config
names one (`training.batched_vec_env.DEFAULT_PHYSICS`).

`RLlibPolicy` drives robots from a checkpoint of `training.rllib_train` with the two calls of
`training.policies` (`reset(env, seed)`, `policy(obs)`), so evaluation can treat it like the
others, whichever env it was trained on. Loading a checkpoint unpickles Python objects: load
only checkpoints you trust.

Needs the `rllib` extra (`pip install -e '.[rllib]'`, in its own venv: Ray pins gymnasium 1.2.2).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import gymnasium
import numpy as np
from numpy.typing import NDArray

try:
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
except ImportError as err:  # pragma: no cover - depends on the optional extra
    raise ImportError(
        "training.rllib_env needs Ray RLlib: pip install -e '.[rllib]' "
        "(in its own venv, see scripts/ci_rllib.sh)"
    ) from err

import curve_env
from training.policies import prepare_episode, reference_actions
from training.vec_env import AdapterOptions, ObsTransform, compose_actions, make_comms

if TYPE_CHECKING:  # the batched SB3 VecEnv is imported where the batched env is built
    from training.batched_vec_env import SlotStep

ENV_NAME = "curve_env_rllib"
"""name under which `register_env` knows the env"""
BATCHED_ENV_NAME = "curve_env_rllib_batched"
"""name under which `register_env` knows `make_batched_env`"""
ARENAS_KEY = "n_arenas"
"""env_config key of the batched env: arenas per env runner"""
NUM_ENVS_KEY = "num_envs"
"""env_config key RLlib's single-agent runner adds for a vector entry point (B x S sub-envs)"""
ADAPTER_KEY = "adapter"
"""env_config key holding `AdapterOptions` fields; without it the env is exposed as it is"""
CHECKPOINT_MARKER = "rllib_checkpoint.json"
"""file RLlib writes at the top of every algorithm checkpoint"""
MODULE_PATH = ("learner_group", "learner", "rl_module")
"""where an algorithm checkpoint keeps its RLModules, one directory per module id"""


class JoinerParallelPettingZooEnv(ParallelPettingZooEnv):
    """`ParallelPettingZooEnv` with spaces for all of `possible_agents`, so joiners are known."""

    def __init__(self, env) -> None:
        super().__init__(env)
        self.possible_agents = list(env.possible_agents)
        self.observation_spaces = {a: env.observation_space(a) for a in self.possible_agents}
        self.action_spaces = {a: env.action_space(a) for a in self.possible_agents}
        self.observation_space = gymnasium.spaces.Dict(self.observation_spaces)
        self.action_space = gymnasium.spaces.Dict(self.action_spaces)
        self.agents = list(env.agents)
        self.env_steps = 0  # over all episodes: shows where runners sampled (env_runner_placement)
        self.robot_steps = 0  # robots that acted, over all episodes (benchmarks.rllib_sampling)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, infos = super().reset(seed=seed, options=options)
        self.agents = list(self.par_env.agents)
        return obs, infos

    def step(self, action_dict: dict):
        obs, rewards, terminateds, truncateds, infos = self.par_env.step(action_dict)
        self.agents = list(self.par_env.agents)
        self.env_steps += 1
        self.robot_steps += len(action_dict)
        # The stock all(...) misses an episode whose last step both truncates and sees a robot
        # leave (that robot is terminated, the others truncated): the env is then empty.
        over = not self.agents
        truncated = over and any(truncateds.values())
        terminateds["__all__"] = over and not truncated
        truncateds["__all__"] = truncated
        return obs, rewards, terminateds, truncateds, infos


class AdaptedParallelEnv:
    """The parallel env seen through `AdapterOptions`: what the policy observes and outputs.

    Observations are `ObsTransform(obs)`; the policy's (A,) action is composed with the comms
    source's full action (`compose_actions`) before the env steps. Agents, joins and leaves are
    the env's own.
    """

    def __init__(self, env, options: AdapterOptions) -> None:
        options.validate()
        self.env = env
        self.options = options
        self.transform = ObsTransform.for_env(env, options.obs_mode)
        self.comms = make_comms(env, options.comms, options.reference_preset) if options.needs_base else None
        self._obs_space = self.transform.space()
        self._act_space = gymnasium.spaces.Box(-1.0, 1.0, shape=(options.action_dim,), dtype=np.float32)
        self._raw: dict[str, NDArray] = {}

    @property
    def possible_agents(self) -> list[str]:
        return self.env.possible_agents

    @property
    def agents(self) -> list[str]:
        return self.env.agents

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """The (shared) space of transformed observations."""
        return self._obs_space

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        """The (shared) space of the policy's output."""
        return self._act_space

    def reset(self, seed: int | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        if self.comms is not None:
            self.comms.reset()
        self._raw = dict(obs)
        return self._map(obs), infos

    def step(self, actions: dict):
        names = list(actions)
        full = {}
        if names:
            learned = np.stack([np.asarray(actions[a], dtype=np.float64) for a in names])
            base = None
            if self.comms is not None:
                ref = self.comms({a: self._raw[a] for a in names})
                base = np.stack([np.asarray(ref[a], dtype=np.float64) for a in names])
            composed = compose_actions(self.options, learned, base)
            full = {a: composed[r] for r, a in enumerate(names)}
        obs, rewards, terminations, truncations, infos = self.env.step(full)
        self._raw = {a: obs[a] for a in self.env.agents}
        return self._map(obs), rewards, terminations, truncations, infos

    def close(self) -> None:
        self.env.close()

    def _map(self, obs: dict[str, NDArray]) -> dict[str, NDArray]:
        if not obs:
            return {}
        mapped = self.transform(np.stack(list(obs.values())))
        return {a: mapped[r] for r, a in enumerate(obs)}


def make_env(env_config: dict[str, Any] | None = None) -> JoinerParallelPettingZooEnv:
    """The RLlib env: EnvConfig keys, plus `AdapterOptions` keys under `"adapter"` if given."""
    cfg = dict(env_config or {})
    adapter = cfg.pop(ADAPTER_KEY, None)
    env = curve_env.parallel_env(**cfg)
    if adapter is not None:
        env = AdaptedParallelEnv(env, AdapterOptions(**adapter))
    return JoinerParallelPettingZooEnv(env)


class BatchedRLlibVectorEnv(gymnasium.vector.VectorEnv):
    """B arenas x S slots of the batched env as a gymnasium `VectorEnv` of B S sub-envs with
    NEXT_STEP autoreset (see the module docstring).

    Arguments:
        env_config: `curve_env.config.EnvConfig` keys (physics "disc" unless given).
        n_arenas: B >= 1.
        options: `AdapterOptions` (default: motion actions and observations, reference comms).
    """

    metadata: ClassVar[dict[str, Any]] = {
        "autoreset_mode": gymnasium.vector.AutoresetMode.NEXT_STEP}

    def __init__(self, env_config: dict[str, Any] | None = None, n_arenas: int = 1,
                 options: AdapterOptions | None = None) -> None:
        from training.batched_vec_env import BatchedCurveVecEnv

        self.venv = BatchedCurveVecEnv(env_config, n_arenas=n_arenas, seed=None, options=options)
        self.options = self.venv.options
        self.n_arenas, self.n_slots = self.venv.n_arenas, self.venv.n_slots
        self.num_envs = self.venv.num_envs
        self.single_observation_space = self.venv.observation_space
        self.single_action_space = self.venv.action_space
        self.observation_space = gymnasium.vector.utils.batch_space(
            self.single_observation_space, self.num_envs)
        self.action_space = gymnasium.vector.utils.batch_space(
            self.single_action_space, self.num_envs)
        self.info_keys = ("active", *self.venv.env.info_keys, "joined")
        """the per-sub-env info keys (each with its `_key` mask, gymnasium's vector layout)"""
        self._filler = np.zeros(self.single_action_space.shape, dtype=np.float64)
        self._resetting = np.zeros(self.num_envs, dtype=bool)
        self._return = np.zeros(self.num_envs)
        self.env_steps = 0
        """batched env steps since construction (each steps every arena)"""
        self.robot_steps = 0
        """robot steps sampled (alive slots that acted, reset steps not counted)"""
        self.robot_returns: list[float] = []
        """returns of the robots' episodes that ended, as RLlib saw them (`pop_robot_returns`)"""

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Every arena's episode from the start; `seed` s gives arena b the seed s + b S, None
        continues the arenas' generators (fresh entropy on the first reset)."""
        if options:
            raise ValueError(f"options: the batched RLlib env takes none, got {options!r}")
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"seed must be None or an integer >= 0, got {seed!r}")
            self.venv.seed(int(seed))
        obs = self.venv.reset()
        self._resetting[:] = False
        self._return[:] = 0.0
        return obs, {"active": self.venv.active, "_active": np.ones(self.num_envs, dtype=bool)}

    def step(self, actions: NDArray):
        """One step of every arena; `actions` (B S, A) in the policy's space."""
        try:
            a = np.array(actions, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"actions must be a numeric array: {err}") from None
        if a.shape != (self.num_envs, *self.single_action_space.shape):
            raise ValueError(f"actions must have shape ({self.num_envs}, "
                             f"{self.single_action_space.shape[0]}), got {a.shape}")
        resetting = self._resetting
        a[resetting] = self._filler
        counted = self.venv.active & ~resetting
        self.venv.step_async(a)
        out = self.venv.step_arrays()
        ended = out.dones & ~resetting
        obs = np.where(ended[:, None], out.terminal, out.obs)
        truncated = ended & out.truncated
        terminated = ended & ~out.truncated
        robot_end = np.flatnonzero(ended & out.finished)  # a robot's end, not an empty stretch's
        self.robot_returns.extend((self._return[robot_end] + out.rewards[robot_end]).tolist())
        rewards = np.where(resetting, np.float32(0.0), out.rewards)
        self._return = np.where(resetting | ended, 0.0, self._return + rewards)
        self._resetting = ended
        self.env_steps += 1
        self.robot_steps += int(counted.sum())
        return obs, rewards, terminated, truncated, self._vector_infos(out)

    def pop_robot_returns(self) -> list[float]:
        """The robots' episode returns since the last call (and forget them)."""
        out, self.robot_returns = self.robot_returns, []
        return out

    def close_extras(self, **kwargs) -> None:
        if hasattr(self, "venv"):  # not when __init__ failed
            self.venv.close()

    def _vector_infos(self, out: SlotStep) -> dict[str, NDArray]:
        """gymnasium's vector infos ({key: (B S,) values, "_key": (B S,) has it}) of a
        `SlotStep`: `active` at every index, the env's info keys where a robot acted (0
        elsewhere, in the key's dtype), `joined` where a joiner ended an empty stretch."""
        infos: dict[str, NDArray] = {"active": out.acted | out.joined,
                                     "_active": np.ones(self.num_envs, dtype=bool)}
        if out.acted.any():
            for key in self.venv.env.info_keys:
                values = out.env_infos[key].reshape(-1)
                infos[key] = np.where(out.acted, values, np.zeros((), dtype=values.dtype))
                infos[f"_{key}"] = out.acted
        if out.joined.any():
            infos["joined"], infos["_joined"] = out.joined, out.joined.copy()
        return infos

def make_batched_env(env_config: dict[str, Any] | None = None) -> BatchedRLlibVectorEnv:
    """The batched RLlib env: EnvConfig keys, `AdapterOptions` keys under `"adapter"`, the
    arenas under `"n_arenas"`; RLlib's `"num_envs"` (`num_envs_per_env_runner`) must be
    n_arenas x max_robots."""
    cfg = dict(env_config or {})
    adapter = cfg.pop(ADAPTER_KEY, None)
    n_arenas = cfg.pop(ARENAS_KEY, 1)
    num_envs = cfg.pop(NUM_ENVS_KEY, None)
    env = BatchedRLlibVectorEnv(cfg, n_arenas, AdapterOptions(**(adapter or {})))
    if num_envs is not None and num_envs != env.num_envs:
        env.close()
        raise ValueError(f"num_envs_per_env_runner must be n_arenas x max_robots = "
                         f"{env.n_arenas} x {env.n_slots} = {env.num_envs}, got {num_envs!r}")
    return env


def is_checkpoint(path: str | Path) -> bool:
    """Whether `path` is an RLlib algorithm checkpoint directory."""
    return (Path(path) / CHECKPOINT_MARKER).is_file()


class RLlibPolicy:
    """The shared module of an RLlib checkpoint (`module_id`, default: the checkpoint's one
    module, "shared" on the PettingZoo env, RLlib's "default_policy" on the batched one), acting
    deterministically (its action mean), through the adapter options saved in its run's
    `config.json`.

    Loading unpickles Python objects: only load checkpoints you trust.
    """

    def __init__(self, path: str | Path, module_id: str | None = None,
                 name: str | None = None) -> None:
        import torch
        from ray.rllib.core.rl_module.rl_module import RLModule

        from training.policies import find_run_config

        self.path = Path(path)
        if not is_checkpoint(self.path):
            raise ValueError(f"{str(self.path)!r} is not an RLlib checkpoint (no {CHECKPOINT_MARKER})")
        found = sorted(p.name for p in self.path.joinpath(*MODULE_PATH).glob("*") if p.is_dir())
        if module_id is None:  # the one module of a run: "shared" (PettingZoo) or RLlib's default
            module_id = found[0] if len(found) == 1 else "shared"
        module_dir = self.path.joinpath(*MODULE_PATH, module_id)
        if not module_dir.is_dir():
            raise ValueError(f"checkpoint {str(self.path)!r} has no module {module_id!r}; "
                             f"it has {found}")
        adapter = find_run_config(self.path).get(ADAPTER_KEY)
        self.options = None if adapter is None else AdapterOptions(**adapter)
        self.module = RLModule.from_checkpoint(module_dir)
        self.module.eval()
        self._dist = self.module.get_inference_action_dist_cls()
        self._torch = torch
        self._transform: ObsTransform | None = None
        self._comms = None
        run = self.path.parent.parent if self.path.parent.name == "checkpoints" else self.path.parent
        self.name = name or (run.name if self.path.name == "checkpoint" else f"{run.name}/{self.path.name}")

    def reset(self, env, seed: int | None = None) -> None:
        """Rebuild the observation transform and comms source for `env`; check the shapes."""
        self._transform, self._comms = prepare_episode(
            env, self.options, self.module.observation_space.shape, f"checkpoint {self.name!r}")

    def __call__(self, obs: dict[str, NDArray]) -> dict[str, NDArray]:
        """agent -> Box(9) env action for every agent in `obs`."""
        if not obs:
            return {}
        names = list(obs)
        x = self._torch.as_tensor(self._transform(np.stack([obs[a] for a in names])))
        with self._torch.no_grad():
            out = self.module.forward_inference({"obs": x})
            act = self._dist.from_logits(out["action_dist_inputs"]).to_deterministic().sample()
        learned = np.clip(act.numpy().astype(np.float64), -1.0, 1.0)
        if self.options is None:
            full = learned
        else:
            full = compose_actions(self.options, learned, reference_actions(self._comms, obs, names))
        full = full.astype(np.float32)
        return {a: full[r] for r, a in enumerate(names)}
