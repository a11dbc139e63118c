"""RLlib adapter: curve_env as a multi-agent env that knows joiners, and a checkpoint as a policy.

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

`RLlibPolicy` drives robots from a checkpoint of `training.rllib_train` with the two calls of
`training.policies` (`reset(env, seed)`, `policy(obs)`), so evaluation can treat it like the
others. Loading a checkpoint unpickles Python objects: load only checkpoints you trust.

Needs the `rllib` extra (`pip install -e '.[rllib]'`, in its own venv: Ray pins gymnasium 1.2.2).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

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

ENV_NAME = "curve_env_rllib"
"""name under which `register_env` knows the env"""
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

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, infos = super().reset(seed=seed, options=options)
        self.agents = list(self.par_env.agents)
        return obs, infos

    def step(self, action_dict: dict):
        obs, rewards, terminateds, truncateds, infos = self.par_env.step(action_dict)
        self.agents = list(self.par_env.agents)
        self.env_steps += 1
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


def is_checkpoint(path: str | Path) -> bool:
    """Whether `path` is an RLlib algorithm checkpoint directory."""
    return (Path(path) / CHECKPOINT_MARKER).is_file()


class RLlibPolicy:
    """The shared module of an RLlib checkpoint, acting deterministically (its action mean),
    through the adapter options saved in its run's `config.json`.

    Loading unpickles Python objects: only load checkpoints you trust.
    """

    def __init__(self, path: str | Path, module_id: str = "shared", name: str | None = None) -> None:
        import torch
        from ray.rllib.core.rl_module.rl_module import RLModule

        from training.policies import find_run_config

        self.path = Path(path)
        if not is_checkpoint(self.path):
            raise ValueError(f"{str(self.path)!r} is not an RLlib checkpoint (no {CHECKPOINT_MARKER})")
        module_dir = self.path.joinpath(*MODULE_PATH, module_id)
        if not module_dir.is_dir():
            found = sorted(p.name for p in self.path.joinpath(*MODULE_PATH).glob("*") if p.is_dir())
            raise ValueError(f"checkpoint {str(self.path)!r} has no module {module_id!r}; it has {found}")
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
