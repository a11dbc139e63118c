"""Tests of training/: the SB3 adapters, train.py (PPO, SAC), policies and evaluate.py."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")
from stable_baselines3.common.env_checker import check_env
from stable_baselines3.common.vec_env import VecCheckNan

from training import evaluate, train
from training.model_files import policy_spec
from training.policies import ModelPolicy, load_policy
from training.vec_env import (AdapterOptions, CurveVecEnv, ObsTransform, compose_actions,
                              supersuit_vec_env)

torch.set_num_threads(1)
CONFIGS = Path(__file__).resolve().parents[1] / "training" / "configs"

SCHEDULED = dict(curves="circle", n_robots=3, max_cycles=120,
                 schedule=[{"t": 1.0, "add": 2}, {"t": 2.0, "remove": 2}, {"t": 3.5, "add": 1},
                           {"t": 4.5, "remove": 1}])


def test_compose_actions_motion_residual_and_full():
    base = np.tile(np.linspace(-0.5, 0.5, 9), (2, 1))
    learned = np.array([[0.3, -0.2], [2.0, -2.0]])
    out = compose_actions(AdapterOptions(), learned, base)
    np.testing.assert_allclose(out[:, :2], [[0.3, -0.2], [1.0, -1.0]])
    np.testing.assert_allclose(out[:, 2:], base[:, 2:])
    res = compose_actions(AdapterOptions(residual=True, residual_scale=0.5), learned, base)
    np.testing.assert_allclose(res[0, :2], base[0, :2] + 0.5 * learned[0])
    full = np.full((2, 9), 0.25)
    opts = AdapterOptions(learn_comms=True, obs_mode="full")
    np.testing.assert_allclose(compose_actions(opts, full, None), full)
    with pytest.raises(ValueError, match="obs_mode='full'"):
        AdapterOptions(learn_comms=True).validate()


@pytest.mark.parametrize("comms", ["reference", "none"])
def test_adapter_invariants_with_joins_and_leaves(comms):
    venv = VecCheckNan(CurveVecEnv(SCHEDULED, n_envs=2, seed=3, options=AdapterOptions(comms=comms)),
                       raise_exception=True)
    inner: CurveVecEnv = venv.venv
    S, D = inner.n_slots, inner.observation_space.shape[0]
    assert S == 6 and inner.num_envs == 12
    obs = venv.reset()
    rng = np.random.default_rng(0)
    robot_episodes = np.zeros(inner.num_envs, dtype=int)  # finished robot episodes per slot
    joins = np.zeros(inner.num_envs, dtype=int)
    truncations = leaves = 0
    n_steps = 1440 if comms == "none" else 480  # whole episodes of 120 steps
    for t in range(1, n_steps + 1):
        assert obs.shape == (inner.num_envs, D) and obs.dtype == np.float32
        assert inner.observation_space.contains(obs[0])
        was_active = inner.active
        np.testing.assert_array_equal(obs[~was_active], 0.0)  # empty slots are masked as zeros
        actions = rng.uniform(-1, 1, size=(inner.num_envs, 2)).astype(np.float32)
        obs, rewards, dones, infos = venv.step(actions)
        end_of_episode = t % SCHEDULED["max_cycles"] == 0
        for i, (d, info) in enumerate(zip(dones, infos)):
            if not info.get("active", False) and not d:
                assert rewards[i] == 0.0
            if not d:
                continue
            term = info["terminal_observation"]
            assert term.shape == (D,) and term.dtype == np.float32
            if info.get("joined"):
                joins[i] += 1
                assert not was_active[i] and rewards[i] == 0.0
                np.testing.assert_array_equal(term, 0.0)
                assert np.any(obs[i] != 0.0)  # the joiner's first observation
            elif was_active[i]:
                robot_episodes[i] += 1
                assert "episode" in info and np.any(term != 0.0)
                if info["TimeLimit.truncated"]:
                    truncations += 1
                    assert end_of_episode
                else:
                    leaves += 1
            else:
                assert end_of_episode  # an empty slot is only done when the episode ends
        if end_of_episode:
            assert dones.all()
            # names are never reused: each slot hosts at most one robot per episode
            assert robot_episodes.max() <= t // SCHEDULED["max_cycles"]
    episodes = n_steps // SCHEDULED["max_cycles"]
    per_copy_episode = 3 + 2 + 1  # robots at reset plus joiners
    assert robot_episodes.sum() == 2 * episodes * per_copy_episode
    assert leaves == 2 * episodes * 3 and truncations == 2 * episodes * 3
    assert joins.sum() == 2 * episodes * 3
    venv.close()


def test_adapter_seeding_is_reproducible():
    def run(seed):
        v = CurveVecEnv(SCHEDULED, n_envs=1, seed=seed, options=AdapterOptions(comms="none"))
        out = [v.reset()]
        for _ in range(30):
            out.append(v.step(np.full((v.num_envs, 2), 0.3, dtype=np.float32))[0])
        v.close()
        return np.stack(out)

    np.testing.assert_array_equal(run(5), run(5))
    assert not np.array_equal(run(5), run(6))


class _OneSlot(gymnasium.Env):
    """A one-robot CurveVecEnv as a gymnasium.Env, so SB3's check_env can inspect it."""

    def __init__(self, options: AdapterOptions) -> None:
        self.venv = CurveVecEnv(dict(curves="circle", n_robots=1, max_cycles=30), seed=0,
                                options=options)
        self.observation_space = self.venv.observation_space
        self.action_space = self.venv.action_space

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            self.venv.seed(seed)
        return self.venv.reset()[0], {}

    def step(self, action):
        obs, r, d, infos = self.venv.step(np.asarray(action)[None])
        info = infos[0]
        truncated = bool(d[0] and info.get("TimeLimit.truncated", False))
        terminated = bool(d[0] and not truncated)
        return (info["terminal_observation"] if d[0] else obs[0]), float(r[0]), terminated, truncated, info


@pytest.mark.parametrize("options", [AdapterOptions(), AdapterOptions(learn_comms=True, obs_mode="full"),
                                     AdapterOptions(residual=True)])
def test_sb3_check_env_on_one_slot(options):
    env = _OneSlot(options)
    check_env(env, warn=True)
    assert env.action_space.shape == (options.action_dim,)


def test_supersuit_path_fixed_robots_bootstraps_time_limit():
    venv = supersuit_vec_env(dict(curves="circle", n_robots=3, max_cycles=25), n_envs=2, seed=0)
    assert venv.num_envs == 6 and venv.action_space.shape == (9,)
    obs = venv.reset()
    assert obs.shape == (6, venv.observation_space.shape[0])
    for t in range(1, 51):
        obs, rewards, dones, infos = venv.step(np.stack([venv.action_space.sample() for _ in range(6)]))
        if t % 25 == 0:
            assert dones.all()
            for info in infos:
                assert info["TimeLimit.truncated"] is True
                assert info["terminal_observation"].shape == obs.shape[1:]
        else:
            assert not dones.any()
    with pytest.raises(ValueError, match="fixed robot set"):
        supersuit_vec_env(SCHEDULED)
    venv.close()


def test_supersuit_path_trains_ppo():
    from stable_baselines3 import PPO

    venv = supersuit_vec_env(dict(curves="circle", n_robots=2, max_cycles=40), n_envs=1, seed=0)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(256)
    assert model.num_timesteps >= 256
    venv.close()


def _train(tmp_path, algo: str, steps: int, *extra: str):
    run = tmp_path / algo
    bar = [] if algo == "sac" else ["--no-progress-bar"]  # SAC runs the default progress bar
    train.main(["--algo", algo, "--total-timesteps", str(steps), "--seed", "0", "--run-dir", str(run),
                "--robots", "3", "--max-cycles", "100", *bar, "--checkpoint-steps",
                str(steps // 2), *extra])
    return run


@pytest.mark.parametrize("algo,steps,extra", [
    ("ppo", 3072, ("--hp", "n_steps=256", "--hp", "batch_size=256", "--hp", "n_epochs=2",
                   "--eval-every", "1536", "--eval-seconds", "3", "--eval-settle", "1")),
    ("sac", 1500, ("--hp", "learning_starts=300", "--hp", "batch_size=64")),
])
def test_train_save_reload_predicts_identical_actions(tmp_path, algo, steps, extra):
    run = _train(tmp_path, algo, steps, *extra)
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["algo"] == algo and cfg["env"]["n_robots"] == 3 and cfg["adapter"]["comms"] == "reference"
    assert (run / "model.zip").is_file() and list((run / "checkpoints").glob("model_*.zip"))
    assert (run / "progress.csv").is_file() and list(run.glob("events.out.tfevents.*"))
    header = (run / "progress.csv").read_text().splitlines()[0]
    assert "reward_terms/distance" in header and "tracking/abs_distance" in header
    if algo == "ppo":
        assert "eval/contacts" in header and (run / "eval.csv").is_file()
    venv = CurveVecEnv(cfg["env"], seed=11, options=AdapterOptions(**cfg["adapter"]))
    obs = venv.reset()
    for _ in range(5):
        obs = venv.step(np.zeros((venv.num_envs, 2), dtype=np.float32))[0]
    pol_a, pol_b = ModelPolicy(run / "model.zip"), ModelPolicy(run / "model.zip")
    a, _ = pol_a.model.predict(obs, deterministic=True)
    b, _ = pol_b.model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a, b)
    from stable_baselines3 import PPO, SAC

    live = {"ppo": PPO, "sac": SAC}[algo].load(run / "model.zip", device="cpu")
    np.testing.assert_array_equal(live.predict(obs, deterministic=True)[0], a)
    venv.close()


def test_evaluate_table_has_every_policy_on_identical_seeds(tmp_path, capsys):
    from stable_baselines3 import PPO

    run = tmp_path / "run"
    run.mkdir()
    venv = CurveVecEnv(dict(curves="circle", n_robots=3, max_cycles=50), seed=0)
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=48, seed=0, device="cpu")
    model.save(run / "model.zip")
    (run / "config.json").write_text(json.dumps({"algo": "ppo", "adapter": {},
                                                 "policy": policy_spec(model)}))
    out = tmp_path / "eval.json"
    doc = evaluate.main(["--policy", "reference", "--policy", "random", "--policy", "zero",
                         "--policy", str(run / "model.zip"), "--episodes", "2", "--seed", "7",
                         "--curve", "circle", "--curve", "ellipse", "--robots", "3",
                         "--seconds", "2", "--settle", "0.5", "--json", str(out),
                         "--plot", str(tmp_path / "plots")])
    printed = capsys.readouterr().out
    names = ["reference", "random", "zero", "run"]
    assert list(doc) == names
    header = next(line for line in printed.splitlines() if line.startswith("| metric"))
    for n in names:
        assert n in header
    saved = json.loads(out.read_text())
    grids = {json.dumps(saved[n]["grid"]) for n in names}
    assert len(grids) == 1 and len(saved["reference"]["grid"]) == 4
    for key in ("curve_distance_mean", "spacing_min_ratio", "contacts", "return_mean", "reward_terms"):
        assert all(key in saved[n] for n in names)
    assert (tmp_path / "plots" / "metrics.png").is_file()
    assert (tmp_path / "plots" / "trajectories.png").is_file()


def test_load_policy_rejects_unknown_names():
    with pytest.raises(ValueError, match="reference"):
        load_policy("greedy")


def test_obs_transform_motion_mode_is_scaled_subset():
    import curve_env

    env = curve_env.parallel_env(curves="circle", n_robots=3)
    obs, _ = env.reset(seed=0)
    tf = ObsTransform.for_env(env, "motion")
    x = tf(np.stack(list(obs.values())))
    assert x.shape == (3, tf.size) and tf.size < env.layout.size
    assert tf.space().contains(x[0])
    full = ObsTransform.for_env(env, "full")
    np.testing.assert_array_equal(full(obs["robot_0"]), obs["robot_0"])


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("*.yaml")), ids=lambda p: p.stem)
def test_every_config_resolves_and_builds(path):
    cfg = train.resolve({"config": str(path)})
    assert cfg["scenario"] == path.stem
    venv = CurveVecEnv(cfg["env"], seed=0, options=AdapterOptions(**cfg["adapter"]))
    venv.reset()
    obs, *_ = venv.step(np.zeros((venv.num_envs, venv.action_space.shape[0]), dtype=np.float32))
    assert obs.shape == (venv.num_envs,) + venv.observation_space.shape
    venv.close()


TWO_CURVES_SCHEDULE = """
scenario: two_curves_schedule
env:
  curves:
    - {type: builtin, name: circle, params: {center: [0.5, 0.75], radius: 0.35}, spacing: 0.43}
    - {type: builtin, name: circle, params: {center: [1.5, 0.75], radius: 0.3}, spacing: 0.47}
  n_robots: 6
  max_robots: 8
  max_cycles: 60
  schedule: [{t: 1.0, add: 2}, {t: 2.0, remove: 2}]
adapter: {comms: reference}
"""
"""two circles (capacities 5 and 4), 2 robots join at 1 s and 2 leave at 2 s"""


def test_batched_training_on_two_curves_with_joins_leaves_and_admission(tmp_path):
    """`--batched 4` runs the whole task: the reference's admission messages, joins and
    leaves, two curves; its model drives the pymunk env through CurveVecEnv as it is."""
    config = tmp_path / "two.yaml"
    config.write_text(TWO_CURVES_SCHEDULE)
    run = tmp_path / "run"
    train.main(["--config", str(config), "--batched", "4", "--total-timesteps", "3072",
                "--hp", "n_steps=32", "--hp", "batch_size=256", "--hp", "n_epochs=1",
                "--seed", "0", "--run-dir", str(run), "--no-progress-bar"])
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["train"]["batched"] == 4 and cfg["env_resolved"]["num_envs"] == 32
    assert cfg["env_resolved"]["physics"] == "disc" and "physics" not in cfg["env"]
    rows = list(csv.DictReader((run / "progress.csv").open()))
    assert int(rows[-1]["time/total_timesteps"]) >= 3072
    assert float(rows[-1]["tracking/admitted_fraction"]) > 0  # admissions happened
    assert float(rows[-1]["rollout/ep_len_mean"]) > 0  # leavers and time limits ended episodes
    venv = CurveVecEnv(cfg["env"], seed=11, options=AdapterOptions(**cfg["adapter"]))
    obs = venv.reset()
    policy = ModelPolicy(run / "model.zip")
    assert policy.model.observation_space == venv.observation_space
    for _ in range(5):
        obs, rew, *_ = venv.step(policy.model.predict(obs, deterministic=True)[0])
    assert np.isfinite(rew).all()
    venv.close()


def test_batched_training_is_deterministic_and_resumes(tmp_path):
    """Two runs of one seed learn the same weights; `--resume` continues a batched run."""
    config = tmp_path / "two.yaml"
    config.write_text(TWO_CURVES_SCHEDULE)
    weights = []
    for name in ("a", "b"):
        train.main(["--config", str(config), "--batched", "2", "--total-timesteps", "512",
                    "--hp", "n_steps=16", "--hp", "batch_size=128", "--hp", "n_epochs=1",
                    "--seed", "3", "--run-dir", str(tmp_path / name), "--no-progress-bar"])
        weights.append(ModelPolicy(tmp_path / name / "model.zip").model.state_dict())
    for k, v in weights[0].items():
        assert torch.equal(v, weights[1][k]), k
    cfg = json.loads((tmp_path / "a" / "config.json").read_text())
    cfg["train"]["total_timesteps"] = 1024  # as a run stopped halfway (SIGTERM) would be
    (tmp_path / "a" / "config.json").write_text(json.dumps(cfg))
    train.main(["--resume", str(tmp_path / "a"), "--no-progress-bar"])
    rows = list(csv.DictReader((tmp_path / "a" / "progress.csv").open()))
    assert int(rows[-1]["time/total_timesteps"]) == 1024


@pytest.mark.parametrize("flags", [("--residual",), ("--obs-mode", "full", "--learn-comms")])
def test_batched_training_takes_the_other_adapters(tmp_path, flags):
    run = _train(tmp_path, "ppo", 128, "--batched", "2", "--hp", "n_steps=32",
                 "--hp", "batch_size=64", "--hp", "n_epochs=1", *flags)
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["adapter"]["residual"] == ("--residual" in flags)
    assert cfg["env_resolved"]["action_dim"] == (9 if "--learn-comms" in flags else 2)
