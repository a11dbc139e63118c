"""The PettingZoo env: PettingZoo's own API tests, determinism, spaces and bad actions."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import textwrap

import numpy as np
import pettingzoo.test as pzt
import pytest

import curve_env
from curve_env import closed_curve_v0
from curve_env.env import INFO_KEYS, LIGHT_INFO_KEYS, CurveTrackingEnv
from curve_env.spaces import Message, MsgType

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

SCHEDULE = [{"t": 1.0, "add": 2}, {"t": 2.0, "remove": 1}, {"t": 3.0, "add": 1, "remove": 2}]


def make(**kw):
    cfg = {"curves": "circle", "n_robots": 4, "max_cycles": 200}
    cfg.update(kw)
    return curve_env.parallel_env(**cfg)


def test_parallel_api_with_joins_and_leaves():
    env = make(schedule=SCHEDULE, max_cycles=120)
    pzt.parallel_api_test(env, num_cycles=120)


def test_parallel_api_two_curves_holonomic():
    env = make(curves=["circle", "peanut"], actuation="holonomic", n_robots=5)
    pzt.parallel_api_test(env, num_cycles=60)


def test_aec_api():
    pzt.api_test(curve_env.env(curves="circle", n_robots=3, max_cycles=50), num_cycles=40)


def test_seed_tests():
    pzt.seed_test(lambda: curve_env.env(curves="circle", n_robots=3, max_cycles=40), num_cycles=20)
    pzt.parallel_seed_test(lambda: make(n_robots=3, max_cycles=40), num_cycles=20)


def test_max_cycles():
    pzt.max_cycles_test(closed_curve_v0)


def test_render_modes():
    pzt.render_test(lambda render_mode=None: curve_env.env(curves="circle", n_robots=3,
                                                           render_mode=render_mode))


def test_state():
    pzt.state_test(curve_env.env(curves="circle", n_robots=3), make(n_robots=3))


def test_registry():
    import gymnasium
    import pettingzoo

    env = pettingzoo.make("parallel", curve_env.PARALLEL_ID, n_robots=2)
    aec = pettingzoo.make("aec", curve_env.PARALLEL_ID, n_robots=2)
    aec.reset(seed=1)
    assert aec.agents == ["robot_0", "robot_1"]
    obs, _ = env.reset(seed=1)
    assert len(obs) == 2
    assert curve_env.SINGLE_ROBOT_ID in gymnasium.registry


def _episode_digest(seed: int, steps: int) -> str:
    env = make(schedule=SCHEDULE + [{"t": 5.0, "add": 2}, {"t": 6.0, "remove": 3}],
               max_cycles=steps, n_robots=6, max_robots=20)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    h = hashlib.sha256()
    while env.agents:
        acts = {a: rng.uniform(-1, 1, 9).astype(np.float32) for a in env.agents}
        obs, rew, term, trunc, _ = env.step(acts)
        for a in sorted(obs):
            h.update(a.encode())
            h.update(np.ascontiguousarray(obs[a]).tobytes())
            h.update(np.float64(rew[a]).tobytes())
            h.update(bytes([term[a], trunc[a]]))
    return h.hexdigest()


def test_full_episode_determinism_in_process():
    assert _episode_digest(3, 300) == _episode_digest(3, 300)
    assert _episode_digest(3, 300) != _episode_digest(4, 300)


def test_determinism_across_processes_2000_steps():
    code = textwrap.dedent(
        f"""
        import sys
        sys.path.insert(0, {os.getcwd()!r})
        from tests.test_env import _episode_digest
        print(_episode_digest(11, 2000))
        """
    )
    digests = set()
    for hashseed in ("1", "12345"):
        env = dict(os.environ, PYTHONHASHSEED=hashseed)
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             env=env, timeout=600, check=True)
        digests.add(out.stdout.strip())
    assert len(digests) == 1
    assert len(next(iter(digests))) == 64


def test_observations_inside_space_every_step():
    env = make(curves=["circle", "warehouse_loop"], schedule=SCHEDULE, max_cycles=150)
    obs, _ = env.reset(seed=0)
    space = env.observation_space("robot_0")
    rng = np.random.default_rng(0)
    while env.agents:
        for a, o in obs.items():
            assert space.contains(o), a
        obs, *_ = env.step({a: rng.uniform(-1, 1, 9).astype(np.float32) for a in env.agents})


def test_spaces_are_the_same_object():
    env = make()
    assert env.observation_space("robot_0") is env.observation_space("robot_1")
    assert env.action_space("robot_0") is env.action_space("robot_0")


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.full(9, np.nan), "NaN"),
        (np.full(9, np.inf), "NaN or inf"),
        (np.zeros(3), "shape"),
        (np.zeros((9, 1)), "shape"),
        ("abc", "numeric"),
    ],
)
def test_bad_actions_name_the_agent(bad, match):
    env = make(n_robots=3)
    env.reset(seed=0)
    acts = {a: env.action_space(a).sample() for a in env.agents}
    acts["robot_1"] = bad
    with pytest.raises(ValueError, match=match) as err:
        env.step(acts)
    assert "robot_1" in str(err.value)


def test_unknown_missing_and_dead_agents():
    env = make(n_robots=3, max_robots=5, dead_actions="raise")
    env.reset(seed=0)
    zero = np.zeros(9, dtype=np.float32)
    with pytest.raises(ValueError, match="unknown agent 'robot_9'"):
        env.step({**{a: zero for a in env.agents}, "robot_9": zero})
    with pytest.raises(ValueError, match="not alive agent 'robot_4'"):
        env.step({**{a: zero for a in env.agents}, "robot_4": zero})
    with pytest.raises(ValueError, match="missing action for agent 'robot_2'"):
        env.step({"robot_0": zero, "robot_1": zero})


def test_actions_for_dead_agents_are_ignored_by_default():
    """A departed robot's action (as torchrl's use_mask=True sends) changes nothing."""
    zero = np.zeros(9, dtype=np.float32)
    runs = []
    for extra in ({}, {"robot_0": np.full(9, np.nan), "robot_4": np.ones(9)}):
        env = make(n_robots=3, max_robots=5)
        env.reset(seed=2)
        env.remove_robots(["robot_0"])
        env.step({a: zero for a in env.agents})
        assert "robot_0" not in env.agents
        obs, *_ = env.step({**{a: zero for a in env.agents}, **extra})
        runs.append(np.stack(list(obs.values())))
        with pytest.raises(ValueError, match="unknown agent 'robot_9'"):
            env.step({**{a: zero for a in env.agents}, "robot_9": zero})
    np.testing.assert_array_equal(runs[0], runs[1])


def test_out_of_bounds_actions_are_clipped():
    a, b = make(n_robots=2), make(n_robots=2)
    a.reset(seed=5)
    b.reset(seed=5)
    big = np.array([5.0, -7.0, 0, -1, -1, -1, -1, -1, -1], dtype=np.float32)
    clipped = np.clip(big, -1, 1)
    oa, *_ = a.step({n: big for n in a.agents})
    ob, *_ = b.step({n: clipped for n in b.agents})
    for n in oa:
        np.testing.assert_array_equal(oa[n], ob[n])


def test_joiners_get_fresh_names_and_leavers_terminate_once():
    env = make(n_robots=3, max_robots=6, max_cycles=100)
    env.reset(seed=0)
    zero = np.zeros(9, dtype=np.float32)
    new = env.add_robots(2)
    assert sorted(new) == ["robot_3", "robot_4"]
    env.remove_robots(["robot_0"])
    obs, _rew, term, _trunc, _info = env.step({a: zero for a in env.agents})
    assert term["robot_0"] is True and "robot_0" not in env.agents
    assert set(obs) == {"robot_0", "robot_1", "robot_2", "robot_3", "robot_4"}
    obs, _rew, term, _trunc, _info = env.step({a: zero for a in env.agents})
    assert "robot_0" not in obs
    assert env.add_robots(1).keys() == {"robot_5"}
    with pytest.raises(ValueError, match="max_robots"):
        env.add_robots(1)


def test_add_robots_observes_the_joiners_without_stepping_the_bus():
    """add_robots between two steps delivers no message and changes no other robot's state:
    the counters, the open attempts, the last step's record and the observation a leaver gets
    back (its last one, with the REQUEST it received in its inbox) stay as the step left them."""
    env = make(n_robots=3, max_robots=6, max_cycles=100, comm_radius=3.0, message_delay=1)
    env.reset(seed=0)
    idle = env.encode_action([0.0, 0.0])
    ask = env.encode_action([0.0, 0.0], message=Message(MsgType.REQUEST, to=1, uid_k=0))
    env.step({"robot_0": ask, "robot_1": idle, "robot_2": idle})  # in flight for one step
    ask2 = env.encode_action([0.0, 0.0], message=Message(MsgType.REQUEST, to=1, uid_k=2))
    obs, *_ = env.step({"robot_0": idle, "robot_1": idle, "robot_2": ask2})
    inbox = env.layout["inbox"]
    assert obs["robot_1"][inbox].any()  # robot_0's request arrived; robot_2's is in flight
    counters, record = repr(env.message_counters), env.record
    opened = dict(env._bus.open)
    new = env.add_robots(1)
    assert list(new) == ["robot_3"] and not new["robot_3"][inbox].any()
    assert repr(env.message_counters) == counters and env.record is record
    assert env._bus.open == opened
    env.remove_robots(["robot_1"])
    out, *_ = env.step({a: idle for a in env.agents if a != "robot_1"})
    np.testing.assert_array_equal(out["robot_1"], obs["robot_1"])
    c = env.message_counters  # robot_2's request, due after add_robots, found its recipient gone
    assert (c.delivered, c.lost) == (1, 1)


def test_reward_terms_reported():
    env = make(n_robots=3)
    env.reset(seed=0)
    _, rew, _, _, info = env.step({a: np.zeros(9, dtype=np.float32) for a in env.agents})
    w = env.cfg.reward
    for a, r in rew.items():
        assert r == pytest.approx(sum(getattr(w, k) * info[a][f"reward_{k}"]
                                      for k in ("distance", "approach", "spacing", "speed",
                                                "collision", "message")))


@pytest.mark.parametrize("mode, keys", [("full", INFO_KEYS), ("light", LIGHT_INFO_KEYS),
                                        ("none", ())])
def test_infos_are_flat_numbers_with_one_key_set(mode, keys):
    """Tensor clients stack infos: flat numbers, the same keys for joiners, leavers, everyone."""
    env = make(n_robots=3, max_robots=5, infos=mode,
               schedule=[{"t": 0.1, "add": 1}, {"t": 0.2, "remove": ["robot_1"]}])
    _, infos = env.reset(seed=0)
    seen = [infos]
    zero = np.zeros(9, dtype=np.float32)
    for step in range(8):
        if step == 5:
            env.remove_robots(["robot_2"])
        *_, infos = env.step({a: zero for a in env.agents})
        seen.append(infos)
    assert {"robot_1", "robot_2", "robot_3"} <= set().union(*seen)  # a joiner and two leavers
    for infos in seen:
        for a, info in infos.items():
            assert tuple(info) == keys, (a, info)
            assert all(type(v) in (bool, int, float) for v in info.values()), (a, info)
    departure = seen[6]["robot_2"]  # seen[k + 1] is step k; remove_robots came before step 5
    if mode != "none":
        assert departure["left"] is True and departure["reward_distance"] == 0.0
        assert not any(i["left"] for infos in seen for a, i in infos.items() if a != "robot_2")
    if mode == "full":
        assert departure["distance"] == seen[5]["robot_2"]["distance"]
        assert departure["messages_sent"] == 0


def test_infos_modes_do_not_change_the_dynamics():
    zero = np.zeros(9, dtype=np.float32)
    runs = []
    for mode in ("full", "none"):
        env = make(n_robots=3, infos=mode)
        env.reset(seed=4)
        for _ in range(5):
            obs, rew, *_ = env.step({a: zero for a in env.agents})
        runs.append((np.stack(list(obs.values())), rew))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    assert runs[0][1] == runs[1][1]


def test_codec_round_trip():
    env = make(n_robots=3)
    msg = Message(MsgType.RING, to=2, uid_k=1, uid_j=0, b0=True, b1=False)
    act = env.encode_action((0.5, -0.25), target=0, message=msg)
    assert env.action_space("robot_0").contains(act)
    motion, target, back = env.decode_action(act)
    np.testing.assert_allclose(motion, [0.5, -0.25], atol=1e-6)
    assert target == 0 and back == msg


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"n_robots": -1}, "n_robots"),
        ({"max_cycles": 0}, "max_cycles"),
        ({"actuation": "tank"}, "actuation"),
        ({"control_dt": float("nan")}, "control_dt"),
        ({"spacing": 0.0}, "spacing"),
        ({"desired_speed": 1.0}, "desired_speed"),
        ({"bogus": 1}, "bogus"),
        ({"infos": "some"}, "infos"),
        ({"dead_actions": "warn"}, "dead_actions"),
        ({"n_robots": 5, "max_robots": 3}, "max_robots"),
        ({"schedule": [{"t": -1, "add": 1}]}, "schedule"),
        ({"robot": {"mass": -0.1}}, "mass"),
        ({"comm_radius": 0.05}, "comm_radius"),
        ({"n_robots": 400}, "fit"),
    ],
)
def test_bad_config_names_the_parameter(kw, name):
    with pytest.raises(ValueError, match=name):
        curve_env.parallel_env(**{"curves": "circle", **kw})


def test_package_functions_survive_importing_the_env_module():
    import curve_env.env

    assert callable(curve_env.env) and callable(curve_env.parallel_env)


def test_float32_and_float64_actions_decode_to_the_same_bits():
    """The codec reads float32 actions as they are and float64 ones too: every decoded field
    has the same bits, at bin edges, outside [-1, 1] and at signed zeros; a NaN or an inf is
    refused either way. Envs stepped with either give the same steps."""
    env = CurveTrackingEnv(curves=["circle", "ellipse"], n_robots=4, physics="disc")
    codec = env.codec
    rng = np.random.default_rng(5)
    # bin edges -1 + 2 b / B of each field (3 target, 5 type, 17 uid bins) and their float32
    # neighbours, where a float32 product (x + 1) / 2 * B would round across an integer
    edges = np.concatenate([-1.0 + 2.0 * np.arange(n + 1) / n for n in (3, 5, 17)])
    edges = edges.astype(np.float32)
    near = np.concatenate([edges, np.nextafter(edges, np.float32(2)),
                           np.nextafter(edges, np.float32(-2))])
    special = np.array([-1.0, 1.0, -0.0, 0.0, 1e-45, -1e-45, 3e38, -3e38, 1.0000001, -1.0000001])
    vals = np.concatenate([rng.uniform(-1.5, 1.5, 900), near, special])
    a32 = rng.permutation(np.resize(vals, 9 * (vals.size // 9 + 1))).astype(np.float32)
    a32 = a32.reshape(-1, 9)
    got, want = codec.decode_finite(a32), codec.decode_finite(a32.astype(np.float64))
    for f in ("motion", "target", "msg_type", "to", "uid_k", "uid_j", "b0", "b1"):
        x, y = getattr(got, f), getattr(want, f)
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), f
    for bad in (np.nan, np.inf):
        a = a32.copy()
        a[3, 4] = bad
        assert codec.decode_finite(a) is None and codec.decode_finite(a.astype(np.float64)) is None
    e32, e64 = (CurveTrackingEnv(curves="circle", n_robots=4, physics="disc") for _ in range(2))
    e32.reset(seed=1)
    e64.reset(seed=1)
    for _ in range(20):
        acts = {a: rng.uniform(-1, 1, 9).astype(np.float32) for a in e32.agents}
        o32, r32, *_ = e32.step(acts)
        o64, r64, *_ = e64.step({a: x.astype(np.float64) for a, x in acts.items()})
        assert r32 == r64 and all(o32[a].tobytes() == o64[a].tobytes() for a in o32)
