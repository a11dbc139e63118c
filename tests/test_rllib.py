"""RLlib adapter (training/rllib_env.py) and trainer (training/rllib_train.py).

Runs only where the `rllib` extra is installed (its own venv: scripts/ci_rllib.sh).
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip(
    "ray.rllib", reason="Ray RLlib is not installed: the rllib extra lives in its own venv "
    "(Ray pins gymnasium 1.2.2); run scripts/ci_rllib.sh"
)
torch = pytest.importorskip("torch", reason="torch is not installed (pip install torch==2.13.0)")

from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

import curve_env
from training import rllib_train
from training.batched_vec_env import BatchedCurveVecEnv
from training.rllib_env import (
    AdaptedParallelEnv,
    JoinerParallelPettingZooEnv,
    RLlibPolicy,
    is_checkpoint,
    make_batched_env,
    make_env,
)
from training.vec_env import AdapterOptions, ObsTransform

torch.set_num_threads(1)

ROOT = Path(__file__).resolve().parents[1]

JOINING = {"curves": ["circle"], "n_robots": 2, "max_cycles": 30,
           "schedule": [{"t": 0.25, "add": 2}, {"t": 0.75, "remove": ["robot_0"]}]}
"""2 robots, 2 more join at step 5, robot_0 leaves at step 15 (control_dt 0.05 s)"""
TWO_CURVES = dict(JOINING, curves=["circle", "ellipse"])
"""JOINING on two curves"""


SB3_CONFIG = """
scenario: circle
env: {curves: [circle], n_robots: 6, max_cycles: 600, reward: {approach: 10.0}}
adapter: {obs_mode: motion, comms: reference}
train: {n_envs: 2}
ppo:
  n_steps: 512
  batch_size: 512
  n_epochs: 5
  learning_rate: 0.0003
  gae_lambda: 0.95
  policy_kwargs: {net_arch: [128, 128], log_std_init: -1.0}
rllib: {vf_clip_param: 50.0}
"""
"""a config in the layout of training/configs/*.yaml"""


def _zero_actions(env) -> dict:
    return {a: np.zeros(9, dtype=np.float32) for a in env.agents}


def test_stock_wrapper_misses_joiners():
    stock = ParallelPettingZooEnv(curve_env.parallel_env(**JOINING))
    assert sorted(stock.possible_agents) == ["robot_0", "robot_1"]
    assert "robot_3" not in stock.observation_space.spaces


def test_spaces_cover_every_possible_agent():
    raw = curve_env.parallel_env(**JOINING)
    env = JoinerParallelPettingZooEnv(raw)
    assert env.possible_agents == [f"robot_{i}" for i in range(4)]
    for a in env.possible_agents:
        assert env.get_observation_space(a) is raw.observation_space(a)
        assert env.get_action_space(a) is raw.action_space(a)
        assert env.observation_space[a] is raw.observation_space(a)
    assert env.agents == ["robot_0", "robot_1"]


def test_joiners_and_leavers_through_an_episode():
    env = JoinerParallelPettingZooEnv(curve_env.parallel_env(**JOINING))
    obs, _ = env.reset(seed=3)
    seen, steps, left = set(obs), 0, None
    while True:
        obs, rew, term, trunc, _ = env.step(_zero_actions(env))
        steps += 1
        seen |= set(obs)
        for a, o in obs.items():
            assert env.get_observation_space(a).contains(o), a
            assert a in rew and a in term and a in trunc
        if term.get("robot_0"):
            left = steps
        assert env.agents == env.par_env.agents
        if term["__all__"] or trunc["__all__"]:
            break
    assert seen == set(env.possible_agents)
    assert left == 15
    assert steps == 30 and trunc["__all__"] and not term["__all__"]


def test_episode_ends_when_a_robot_leaves_on_the_last_step():
    cfg = dict(JOINING, schedule=[{"t": 1.5, "remove": ["robot_1"]}])
    env = JoinerParallelPettingZooEnv(curve_env.parallel_env(**cfg))
    env.reset(seed=0)
    for _ in range(30):
        _, _, term, trunc, _ = env.step(_zero_actions(env))
    assert term["robot_1"] and not trunc["robot_1"] and trunc["robot_0"]
    assert trunc["__all__"] and not term["__all__"] and env.agents == []


def test_adapter_spaces_and_actions_with_joiners():
    env = make_env({**JOINING, "adapter": {"obs_mode": "motion", "comms": "reference"}})
    adapted = env.par_env
    assert isinstance(adapted, AdaptedParallelEnv)
    space = adapted.transform.space()
    assert all(env.get_action_space(a).shape == (2,) for a in env.possible_agents)
    assert all(env.get_observation_space(a) == space for a in env.possible_agents)
    obs, _ = env.reset(seed=1)
    seen = set(obs)
    while True:
        obs, _, term, trunc, _ = env.step({a: np.ones(2, dtype=np.float32) for a in env.agents})
        seen |= set(obs)
        assert all(space.contains(o) for o in obs.values())
        if term["__all__"] or trunc["__all__"]:
            break
    assert seen == set(env.possible_agents)


EMPTIED = dict(TWO_CURVES, schedule=[{"t": 0.25, "add": 1},
                                     {"t": 0.5, "remove": ["robot_0", "robot_1", "robot_2"]}])
"""2 robots, 1 joins at step 5, all leave at step 10: the arenas end by emptying (terminated)"""


@pytest.mark.parametrize("config", [TWO_CURVES, EMPTIED], ids=["time_limit", "emptied"])
def test_batched_rllib_env_is_the_batched_env(config):
    """With the adapter that changes nothing (full observation, learned Box(9) action), every
    sub-env (arena b, slot s) reports what `curve_env.batched_env` gives for arena b, slot s
    with the same seed and actions: its last observation and reward where a stretch ends (then
    a reset step: filler action 0, the current observation, reward 0), joins, leaves and arena
    restarts included; a second env with the same seed gives the same."""
    B, seed, steps = 3, 7, 75  # at least two arena restarts
    adapter = {"obs_mode": "full", "learn_comms": True, "comms": "none"}
    envs = [make_batched_env({**config, "adapter": adapter, "n_arenas": B}) for _ in range(2)]
    ref = curve_env.batched_env(B, physics="disc", **config)
    S, N = ref.n_slots, B * ref.n_slots
    outs = [e.reset(seed=seed) for e in envs]
    robs, _ = ref.reset(options={"arena_seeds": [seed + b * S for b in range(B)]})
    assert all(np.array_equal(o, robs.reshape(N, -1)) for o, _ in outs)
    resetting = np.zeros(N, dtype=bool)
    rng = np.random.default_rng(0)
    seen = {"join": 0, "leave": 0, "arena end": 0, "robot reset step": 0}
    for _ in range(steps):
        actions = rng.uniform(-1.0, 1.0, size=(N, 9)).astype(np.float32)
        acted = ref.alive.reshape(-1).copy()
        outs = [e.step(actions) for e in envs]
        full = np.where(resetting[:, None], 0.0, actions)
        robs, rrew, rterm, rtrunc, rinf = ref.step(full.reshape(B, S, 9))
        obs, rew, term, trunc, infos = outs[0]
        for a, b in zip(outs[0][:4], outs[1][:4]):
            assert np.array_equal(a, b)
        now = robs.reshape(N, -1)
        last = (rinf["final_obs"] if rinf["ended"].any() else robs).reshape(N, -1)
        ended = np.repeat(rinf["ended"], S)
        joined = ~acted & rinf["alive"].reshape(-1) & ~ended
        robot = acted & ~resetting
        np.testing.assert_array_equal(obs[resetting], now[resetting])
        np.testing.assert_array_equal(obs[robot], last[robot])
        np.testing.assert_array_equal(obs[~resetting & ~acted], 0.0)
        np.testing.assert_array_equal(rew[robot], rrew.reshape(-1)[robot].astype(np.float32))
        np.testing.assert_array_equal(rew[~robot], 0.0)
        np.testing.assert_array_equal(term[robot], rterm.reshape(-1)[robot])
        np.testing.assert_array_equal(trunc[robot], rtrunc.reshape(-1)[robot])
        empty = ~resetting & ~acted
        np.testing.assert_array_equal(term[empty], joined[empty])
        np.testing.assert_array_equal(trunc[empty], ended[empty])
        assert not (term | trunc)[resetting].any()
        for key in ("reward_distance", "reward_spacing", "u", "distance"):
            np.testing.assert_array_equal(infos[key][robot], rinf[key].reshape(-1)[robot])
        assert infos["active"][robot].all() and not infos["active"][empty & ~joined].any()
        seen["join"] += int((joined & ~resetting).sum())
        seen["leave"] += int((robot & rterm.reshape(-1)).sum())
        seen["arena end"] += int(rinf["ended"].sum())
        seen["robot reset step"] += int((resetting & acted).sum())
        resetting = term | trunc
    assert all(seen.values()), seen
    assert envs[0].robot_returns == envs[1].robot_returns and envs[0].robot_returns


def test_batched_rllib_env_takes_the_adapter_options():
    """The training adapter (motion observations, motion actions, reference messages): the
    spaces `AdapterOptions` and `ObsTransform` make, and between stretch ends the observations
    and rewards of `BatchedCurveVecEnv` (the SB3 batched front end) driven by the same actions."""
    B, seed = 2, 3
    adapter = {"obs_mode": "motion", "comms": "reference", "residual": True}
    env = make_batched_env({**TWO_CURVES, "adapter": adapter, "n_arenas": B})
    sb3 = BatchedCurveVecEnv(TWO_CURVES, n_arenas=B, seed=None, options=AdapterOptions(**adapter))
    transform = ObsTransform.for_env(sb3.env, "motion")
    assert env.single_observation_space == transform.space()
    assert env.single_action_space.shape == (2,) and env.num_envs == B * sb3.n_slots
    assert env.observation_space.shape == (env.num_envs, transform.size)
    obs, _ = env.reset(seed=seed)
    sb3.seed(seed)
    np.testing.assert_array_equal(obs, sb3.reset())
    resetting = np.zeros(env.num_envs, dtype=bool)
    rng = np.random.default_rng(1)
    compared = 0
    for _ in range(40):
        actions = rng.uniform(-1.0, 1.0, size=(env.num_envs, 2))
        obs, rew, term, trunc, _ = env.step(actions)
        sobs, srew, sdone, _ = sb3.step(np.where(resetting[:, None], 0.0, actions))
        same = ~resetting & ~sdone
        np.testing.assert_array_equal(obs[same], sobs[same])
        np.testing.assert_array_equal(rew[same], srew[same])
        compared += int((same & sb3.active).sum())
        resetting = term | trunc
    assert compared > 0


def test_batched_rllib_env_bad_input():
    with pytest.raises(ValueError, match="num_envs_per_env_runner"):
        make_batched_env({**JOINING, "n_arenas": 2, "num_envs": 5})
    with pytest.raises(ValueError, match="n_arenas"):
        make_batched_env({**JOINING, "n_arenas": 0})
    env = make_batched_env({**JOINING, "n_arenas": 2})
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"arena_seeds": [0, 1]})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="actions"):
        env.step(np.zeros((env.num_envs, 9)))
    with pytest.raises(ValueError, match="batched"):
        rllib_train.main(["--batched", "-1", "--run-dir", "/nonexistent/never"])


def test_batched_ppo_two_curves_joiners_same_seed_same_run(tmp_path, monkeypatch):
    """`--batched`: PPO on 4 arenas of two curves with joins and leaves, twice with one seed:
    the same progress and weights; the checkpoint then drives the PettingZoo env."""
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    argv = ["--curves", "circle", "--curves", "ellipse", "--robots", "2", "--max-cycles", "30",
            "--schedule", json.dumps(JOINING["schedule"]), "--batched", "4", "--iterations", "2",
            "--hp", "n_steps=16", "--hp", "batch_size=64", "--hp", "n_epochs=1", "--seed", "1",
            "--checkpoint-every", "0"]
    runs = [rllib_train.main(argv + ["--run-dir", str(tmp_path / f"run{i}")]) for i in range(2)]
    config = json.loads((runs[0] / "config.json").read_text())
    assert config["run"]["batched"] == 4 and config["run"]["num_envs_per_env_runner"] == 16
    assert config["training"]["train_batch_size_per_learner"] == 16 * 4 * 4
    rows = [list(csv.DictReader((r / "progress.csv").open())) for r in runs]
    for row in rows:
        for r in row:
            del r["seconds"]
    assert rows[0] == rows[1] and len(rows[0]) == 2
    last = rows[0][-1]
    assert int(last["time/total_timesteps"]) >= 2 * 256
    assert 0 < int(last["robot_steps"]) < int(last["time/total_timesteps"])  # empty slots too
    assert np.isfinite(float(last["rollout/ep_rew_mean"]))
    policies = [RLlibPolicy(r / "checkpoint") for r in runs]
    weights = [p.module.state_dict() for p in policies]
    assert weights[0].keys() == weights[1].keys()
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])
    policy = policies[0]
    assert policy.options == AdapterOptions(**config["adapter"])
    env = curve_env.parallel_env(**TWO_CURVES)
    obs, _ = env.reset(seed=5)
    policy.reset(env, seed=5)
    while env.agents:
        actions = policy({a: obs[a] for a in env.agents})
        assert set(actions) == set(env.agents)
        assert all(a.shape == (9,) and np.all(np.abs(a) <= 1.0) for a in actions.values())
        obs, *_ = env.step(actions)


def test_packaged_config_by_name_and_runner_resources():
    config = rllib_train.resolve({"config": "circle", "runner_resource": ["slot=1", "gpu_box=0.5"]})
    assert config["scenario"] == "circle" and config["config_file"] == "circle"
    assert config["run"]["runner_resources"] == {"slot": 1.0, "gpu_box": 0.5}
    ppo = rllib_train.ppo_config(config)
    assert ppo.custom_resources_per_env_runner == {"slot": 1.0, "gpu_box": 0.5}


def test_sb3_config_maps_to_rllib(tmp_path):
    path = tmp_path / "circle.yaml"
    path.write_text(SB3_CONFIG)
    config = rllib_train.resolve({"config": str(path), "robots": 4})
    assert config["scenario"] == "circle" and config["env"]["n_robots"] == 4
    assert config["adapter"]["obs_mode"] == "motion" and config["adapter"]["comms"] == "reference"
    t = config["training"]
    assert t["train_batch_size_per_learner"] == 512 * 2 and t["minibatch_size"] == 512
    assert t["num_epochs"] == 5 and t["lambda_"] == 0.95 and t["lr"] == 0.0003
    assert t["model_config"]["fcnet_hiddens"] == [128, 128]
    assert t["vf_clip_param"] == 50.0 and config["env"]["reward"]["approach"] == 10.0
    assert config["ignored_hyperparameters"] == ["policy_kwargs.log_std_init"]


def test_one_training_iteration_with_joiners(tmp_path, monkeypatch):
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    run_dir = tmp_path / "run"
    argv = ["--robots", "2", "--max-cycles", "30", "--schedule", json.dumps(JOINING["schedule"]),
            "--iterations", "1", "--hp", "n_steps=120", "--hp", "batch_size=60",
            "--hp", "n_epochs=1", "--num-env-runners", "0", "--seed", "1",
            "--run-dir", str(run_dir), "--checkpoint-every", "0"]
    assert rllib_train.main(argv) == run_dir

    config = json.loads((run_dir / "config.json").read_text())
    assert config["env"]["n_robots"] == 2 and config["adapter"]["obs_mode"] == "motion"
    assert config["training"]["train_batch_size_per_learner"] == 120
    rows = list(csv.DictReader((run_dir / "progress.csv").open()))
    assert len(rows) == 1 and int(rows[0]["time/total_timesteps"]) >= 120
    assert int(rows[0]["robot_steps"]) > int(rows[0]["time/total_timesteps"])  # 2 to 4 robots
    assert is_checkpoint(run_dir / "checkpoint")

    policy = RLlibPolicy(run_dir / "checkpoint")
    assert policy.name == "run" and policy.options == AdapterOptions(**config["adapter"])
    env = curve_env.parallel_env(**JOINING)
    obs, _ = env.reset(seed=5)
    policy.reset(env, seed=5)
    while env.agents:
        actions = policy({a: obs[a] for a in env.agents})  # obs also holds the leaver's last
        assert set(actions) == set(env.agents)
        assert all(a.shape == (9,) and np.all(np.abs(a) <= 1.0) for a in actions.values())
        obs, *_ = env.step(actions)


def test_stock_parallel_wrapper_trains_a_ppo_iteration(monkeypatch):
    """RLlib's own ParallelPettingZooEnv around the env, no adapter of ours, as RLlib's
    pettingzoo_parameter_sharing example wires it: one shared module for a fixed robot set."""
    import ray
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env

    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    register_env("curve_env_stock", lambda cfg: ParallelPettingZooEnv(curve_env.parallel_env(**cfg)))
    config = (
        PPOConfig()
        .environment("curve_env_stock", env_config={"n_robots": 3, "max_cycles": 40})
        .env_runners(num_env_runners=0)
        .multi_agent(policies={"p0"}, policy_mapping_fn=lambda aid, *args, **kwargs: "p0")
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={"p0": RLModuleSpec()}))
        .training(train_batch_size_per_learner=120, minibatch_size=60, num_epochs=1)
        .debugging(seed=0)
    )
    ray.init(num_cpus=1, include_dashboard=False)
    try:
        algo = config.build_algo()
        try:
            result = algo.train()
        finally:
            algo.stop()
    finally:
        ray.shutdown()
    runners = result["env_runners"]
    assert result["num_env_steps_sampled_lifetime"] >= 120
    per_robot = runners["num_agent_steps_sampled_lifetime"]
    assert set(per_robot) == {"robot_0", "robot_1", "robot_2"}
    assert len(set(per_robot.values())) == 1  # a fixed set: every robot acts at every step
    assert runners["num_episodes_lifetime"] >= 3  # 40-step episodes
    assert np.isfinite(runners["episode_return_mean"])


def test_two_ray_nodes_place_env_runners_on_both(tmp_path):
    """scripts/ray_two_nodes.py: a head node and one more (ray.cluster_utils.Cluster) on this
    machine, training.rllib_train against them; each runner must run and sample on its own node."""
    out = tmp_path / "summary.json"
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "SDL_VIDEODRIVER": "dummy"}
    done = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "ray_two_nodes.py"), "--iterations", "2",
         "--run-dir", str(tmp_path / "run"), "--json", str(out)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    summary = json.loads(out.read_text())
    assert sorted(summary["nodes"].values()) == ["head", "worker"]
    runners = summary["runners"]
    assert sorted(r["node"] for r in runners) == ["head", "worker"]
    assert len({r["node_id"] for r in runners}) == 2 and len({r["pid"] for r in runners}) == 2
    assert all(r["env_steps"] > 0 for r in runners)
    rows = summary["iterations"]
    assert [int(r["iteration"]) for r in rows] == [1, 2]
    assert sum(r["env_steps"] for r in runners) >= int(rows[-1]["time/total_timesteps"]) >= 400
    assert is_checkpoint(tmp_path / "run" / "checkpoint")


def test_bad_config_fails_before_ray_starts(tmp_path):
    with pytest.raises(ValueError, match="n_robots"):
        rllib_train.main(["--robots", "-1", "--run-dir", str(tmp_path / "run")])
    with pytest.raises(ValueError, match="iterations"):
        rllib_train.main(["--iterations", "0", "--run-dir", str(tmp_path / "run")])
    for bad in ("slot=0", "slot", "=1", "slot=nan"):
        with pytest.raises(ValueError, match="runner_resource must be NAME=AMOUNT"):
            rllib_train.main(["--runner-resource", bad, "--run-dir", str(tmp_path / "run")])
    with pytest.raises(ValueError, match="neither a file nor a packaged config"):
        rllib_train.main(["--config", "no_such_config", "--run-dir", str(tmp_path / "run")])
    assert not (tmp_path / "run").exists()
