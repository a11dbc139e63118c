"""Reward terms are registered functions whose weights are looked up by name
(`curve_env.rewards`): a new term is one decorated function, and the env weighs it, reports it
as `reward_<term>` and validates its weight like the built-in ones."""

from __future__ import annotations

import numpy as np
import pytest

import curve_env
from curve_env import rewards
from curve_env.rewards import RewardInputs, RewardWeights


@pytest.fixture
def registry(monkeypatch):
    """A copy of the registry for one test: terms registered in it vanish afterwards."""
    monkeypatch.setattr(rewards, "_REGISTRY", dict(rewards._REGISTRY))


def test_a_new_term_is_one_function(registry):
    @rewards.term("reverse", weight=0.0)
    def reverse(x: RewardInputs):
        """-max(-along-curve speed, 0) / v_max: moving against the direction of travel"""
        return -np.maximum(-x.along_speed, 0.0) / x.max_speed

    env = curve_env.parallel_env(curves="circle", n_robots=4, reward={"reverse": 3.0})
    assert env.unwrapped.reward_terms[-1] == "reverse"
    env.reset(seed=1)
    back = env.unwrapped.encode_action([-1.0, 0.0])  # full speed backwards
    seen = 0.0
    for _ in range(10):
        _, rew, _, _, info = env.step({a: back for a in env.agents})
        for a, r in rew.items():
            terms = {t: info[a][f"reward_{t}"] for t in env.unwrapped.reward_terms}
            weights = env.unwrapped.cfg.reward
            assert r == pytest.approx(sum(weights[t] * v for t, v in terms.items()), abs=1e-12)
            seen = min(seen, terms["reverse"])
    assert seen < 0.0  # robots driving backwards along the curve pay the new term

    with pytest.raises(ValueError, match=r"reward\.reverse"):
        curve_env.parallel_env(curves="circle", reward={"reverse": -1.0})
    with pytest.raises(ValueError, match="unknown key"):
        curve_env.parallel_env(curves="circle", reward={"revers": 1.0})


def test_the_built_in_terms_keep_their_order_and_defaults():
    w = RewardWeights()
    assert tuple(w) == rewards.TERMS == ("distance", "approach", "spacing", "speed",
                                         "collision", "message")
    assert (w.distance, w.approach, w.spacing, w.speed, w.collision, w.message) == (
        1.0, 0.2, 1.0, 0.5, 1.0, 0.01)
    assert RewardWeights(speed=2.0) == RewardWeights(speed=2.0) != w
    assert hash(RewardWeights(speed=2.0)) == hash(RewardWeights(speed=2.0))


def test_compute_adds_weighted_terms_in_order():
    x = RewardInputs(admitted=np.array([True, False]), distance=np.array([0.02, -0.5]),
                     spacing=np.array([0.2, 0.2]), ring_gap=np.array([[0.15, 0.3], [0.0, 0.0]]),
                     has_ring=np.array([True, False]), along_speed=np.array([0.05, 0.0]),
                     desired_speed=np.array([0.08, 0.08]), max_speed=0.129,
                     contacts=np.array([1.0, 0.0]), sent=np.array([0.0, 2.0]))
    total, terms = rewards.compute(RewardWeights(), x)
    expected = np.array([[-0.2, 0.0], [0.0, -0.5], [-0.25, 0.0],
                         [-0.03 / 0.129, 0.0], [-1.0, 0.0], [0.0, -2.0]])
    np.testing.assert_allclose(terms, expected, rtol=1e-12, atol=1e-15)
    w = np.array([1.0, 0.2, 1.0, 0.5, 1.0, 0.01])
    np.testing.assert_allclose(total, w @ expected, rtol=1e-12)


@pytest.mark.parametrize("name, weight, match", [
    ("distance", 1.0, "already registered"), ("not a name", 1.0, "identifier"),
    ("fine", float("nan"), "finite"), ("fine", -1.0, "finite"), ("fine", True, "finite")])
def test_registering_a_bad_term_raises(registry, name, weight, match):
    with pytest.raises(ValueError, match=match):
        rewards.term(name, weight)


def test_weights_are_immutable_and_reject_non_string_keys():
    w = RewardWeights()
    with pytest.raises(AttributeError):
        w.distance = 2.0
    with pytest.raises(ValueError, match="not term names"):
        curve_env.parallel_env(curves="circle", reward={1: 1.0})
