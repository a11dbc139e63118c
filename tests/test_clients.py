"""The env through the RL clients researchers use, each as its own docs show, no adapter of ours.

torchrl (PettingZooWrapper, use_mask=True), SuperSuit + Stable-Baselines3, Gymnasium's make /
make_vec with its standard wrappers (RecordVideo included) and tianshou. A client that is not
installed (extras `clients`, `train`, `render`) skips with the reason; RLlib has its own module.
"""

from __future__ import annotations

import os

import gymnasium
import numpy as np
import pytest

import curve_env
from curve_env.env import INFO_KEYS

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

LEAVE = {"curves": "circle", "n_robots": 3, "max_cycles": 30,
         "schedule": [{"t": 0.2, "remove": ["robot_1"]}]}
"""a robot leaves at step 4; nobody joins: torchrl's PettingZooWrapper builds its info specs from
the reset infos of every possible agent, so an agent absent at reset (a joiner) fails inside
torchrl itself (KeyError in `_init_env`)"""


def _torchrl():
    torch = pytest.importorskip("torch", reason="torch is in the `train` extra")
    torch.set_num_threads(1)
    libs = pytest.importorskip("torchrl.envs", reason="torchrl is in the `clients` extra")
    return torch, libs


TORCHRL_PZ_WARNING = "ignore:PettingZoo in TorchRL is tested using version == 1.24.3"
"""torchrl 0.15 warns on every PettingZoo but 1.24.3; we run 1.28"""


@pytest.mark.filterwarnings(TORCHRL_PZ_WARNING)
def test_torchrl_pettingzoo_wrapper_specs_and_a_robot_leaving_under_the_mask():
    torch, envs = _torchrl()
    from torchrl.envs.utils import check_env_specs

    # done_on_any=False: one robot leaving does not end the episode for the others
    env = envs.PettingZooWrapper(env=curve_env.parallel_env(**LEAVE), use_mask=True,
                                 done_on_any=False, seed=0)
    check_env_specs(env)
    assert set(env.observation_spec["robot", "info"].keys()) == set(INFO_KEYS)
    td = env.rollout(12, break_when_any_done=False)  # random actions for all 3, dead or alive
    mask = td["next", "robot", "mask"].reshape(12, 3)
    done = td["next", "robot", "done"].reshape(12, 3)
    assert mask[:3].all() and not mask[3:, 1].any() and mask[:, [0, 2]].all()
    assert done[3:, 1].all() and not done[:, [0, 2]].any() and not done[:3].any()
    dist = td["next", "robot", "info", "distance"].reshape(12, 3)
    assert torch.isfinite(dist).all() and (dist[:, 0] != 0).all()


@pytest.mark.filterwarnings(TORCHRL_PZ_WARNING)
def test_torchrl_rollout_needs_dead_actions_ignored():
    """use_mask=True sends an action for every agent of the group, departed ones included."""
    _, envs = _torchrl()
    env = envs.PettingZooWrapper(env=curve_env.parallel_env(**LEAVE, dead_actions="raise"),
                                 use_mask=True, done_on_any=False, seed=0)
    with pytest.raises(ValueError, match="not alive agent 'robot_1'"):
        env.rollout(12, break_when_any_done=False)


def test_supersuit_vec_env_trains_sb3_ppo():
    torch = pytest.importorskip("torch", reason="torch is in the `train` extra")
    torch.set_num_threads(1)
    ss = pytest.importorskip("supersuit", reason="supersuit is in the `train` extra")
    sb3 = pytest.importorskip("stable_baselines3", reason="stable-baselines3 is in the `train` extra")

    env = curve_env.parallel_env(curves="circle", n_robots=3, max_cycles=50)
    venv = ss.pettingzoo_env_to_vec_env_v1(env)
    venv = ss.concat_vec_envs_v1(venv, 2, num_cpus=0, base_class="stable_baselines3")
    assert venv.num_envs == 6
    # no seed=: SuperSuit 3.11's ConcatVecEnv has no seed() for SB3 to call (SuperSuit's own
    # tutorial passes none either); training/vec_env.py's SuperSuitSB3VecEnv fixes that
    model = sb3.PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, device="cpu")
    model.learn(total_timesteps=384)  # two rollouts of 6 x 32 robot-steps, one update each
    assert model.num_timesteps == 384
    obs = venv.reset()
    act, _ = model.predict(obs, deterministic=True)
    assert act.shape == (6, 9) and np.isfinite(act).all()
    venv.close()


def test_gymnasium_make_with_standard_wrappers_and_record_video(tmp_path):
    pytest.importorskip("moviepy", reason="moviepy is in the `render` extra")
    pytest.importorskip("pygame", reason="pygame-ce is in the `render` extra")
    from gymnasium import wrappers

    env = gymnasium.make(curve_env.SINGLE_ROBOT_ID, curves=["ellipse"], max_cycles=100,
                         render_mode="rgb_array")
    env = wrappers.TimeLimit(env, max_episode_steps=15)
    env = wrappers.ClipAction(env)
    env = wrappers.NormalizeObservation(env)
    env = wrappers.RecordEpisodeStatistics(env)
    env = wrappers.RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda ep: ep == 0,
                               disable_logger=True)
    env.action_space.seed(0)
    obs, info = env.reset(seed=0)
    steps, done = 0, False
    while not done:
        obs, _, term, trunc, info = env.step(env.action_space.sample() * 3.0)  # clipped
        steps += 1
        done = term or trunc
    env.close()
    assert steps == 15 and trunc and info["episode"]["l"] == 15
    assert np.isfinite(obs).all() and np.isfinite(info["reward_distance"])
    videos = list((tmp_path / "videos").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 0


def test_gymnasium_make_vec_with_vector_wrappers():
    from gymnasium.wrappers import vector

    venv = gymnasium.make_vec(curve_env.SINGLE_ROBOT_ID, num_envs=2, vectorization_mode="sync",
                              curves=["circle"], neighbours=1, max_cycles=10)
    venv = vector.ClipAction(venv)
    venv = vector.NormalizeObservation(venv)
    venv = vector.RecordEpisodeStatistics(venv)
    obs, infos = venv.reset(seed=[0, 1])
    assert obs.shape == (2, venv.single_observation_space.shape[0])
    for _ in range(10):
        obs, _, term, trunc, infos = venv.step(np.zeros((2, 2), dtype=np.float32))
    assert trunc.all() and not term.any()
    assert list(venv.length_queue) == [10, 10]
    assert infos["reward_distance"].shape == (2,)  # flat infos stack into arrays


def test_tianshou_pettingzoo_env_in_a_vector_env_with_a_collector():
    torch = pytest.importorskip("torch", reason="torch is in the `train` extra")
    torch.set_num_threads(1)
    pytest.importorskip("tianshou", reason=(
        "tianshou is in the `clients` extra; tianshou >= 1.0 needs virtualenv < 21, whose every "
        "release needs filelock < 4, so it does not install beside filelock >= 4"))
    from tianshou.algorithm.algorithm_base import RandomActionPolicy
    from tianshou.algorithm.multiagent.marl import MultiAgentPolicy
    from tianshou.data import Collector, VectorReplayBuffer
    from tianshou.env import DummyVectorEnv, PettingZooEnv

    def make():
        return PettingZooEnv(curve_env.env(curves="circle", n_robots=2, max_cycles=20))

    probe = make()
    policy = MultiAgentPolicy({a: RandomActionPolicy(probe.action_space) for a in probe.agents})
    venv = DummyVectorEnv([make, make])
    collector = Collector(policy, venv, VectorReplayBuffer(200, len(venv)))
    collector.reset()
    stats = collector.collect(n_step=100)  # 2 robots x 20 cycles = 40 AEC steps an episode
    assert stats.n_collected_steps == 100 and stats.n_collected_episodes >= 2
    batch, _ = collector.buffer.sample(0)
    assert np.isfinite(batch.info["reward_distance"]).all()
    venv.close()
