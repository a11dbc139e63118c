"""The task hook (`curve_env.scenario`): a scenario is one `CurveTask` subclass, and the env
asks it where robots appear, how observations and rewards are made and whether to referee."""

from __future__ import annotations

import numpy as np
import pytest

import curve_env
from curve_env import rewards
from curve_env.scenario import CurveTask

CORNER = ((0.0, 0.0), (0.7, 0.6))
"""[m] lower left corner of the arena"""


class CornerStart(CurveTask):
    """Robots appear in the lower left corner, and the referee is off."""

    def __init__(self, cfg) -> None:
        super().__init__(cfg)
        self.referee = False

    def spawn(self, rng, placed, k):
        return super().spawn(rng, placed, k, region=CORNER)


class Crowding(CurveTask):
    """Observations with the distance field doubled, to see that the env takes the task's rows."""

    def observe(self, inp):
        obs = super().observe(inp)
        obs[:, self.layout["curve_distance"]] *= 2.0
        return obs


def test_the_default_task_is_the_papers():
    env = curve_env.parallel_env(curves="circle", n_robots=3).unwrapped
    assert type(env.task) is CurveTask and env.layout is env.task.layout
    assert env.reward_terms == rewards.TERMS


def test_a_subclass_moves_the_spawn_and_switches_the_referee_off():
    env = curve_env.parallel_env(curves="circle", n_robots=6, task=CornerStart, max_robots=8)
    env.reset(seed=4)
    r = env.unwrapped.cfg.robot.radius
    pos = env.unwrapped.record.position
    assert (pos >= r).all() and (pos[:, 0] <= CORNER[1][0] - r).all() and (pos[:, 1] <= CORNER[1][1] - r).all()
    assert env.unwrapped._bus.referee is False
    new = env.unwrapped.add_robots(2)
    assert len(new) == 2
    # the default task spreads robots over the whole arena
    plain = curve_env.parallel_env(curves="circle", n_robots=6)
    plain.reset(seed=4)
    assert (plain.unwrapped.record.position[:, 0] > CORNER[1][0]).any()


def test_the_env_uses_the_tasks_observations():
    a = curve_env.parallel_env(curves="circle", n_robots=3)
    b = curve_env.parallel_env(curves="circle", n_robots=3, task=Crowding)
    oa, _ = a.reset(seed=2)
    ob, _ = b.reset(seed=2)
    sl = a.unwrapped.layout["curve_distance"]
    for name in oa:
        np.testing.assert_array_equal(ob[name][sl], 2.0 * oa[name][sl])


@pytest.mark.parametrize("bad", ["curves", CurveTask(curve_env.parallel_env(curves="circle").unwrapped.cfg), int])
def test_a_task_that_is_not_a_curvetask_subclass_is_refused(bad):
    with pytest.raises(ValueError, match="task must be"):
        curve_env.parallel_env(curves="circle", task=bad)


def test_a_region_without_room_is_refused():
    env = curve_env.parallel_env(curves="circle", n_robots=1).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="spawn region"):
        env.task.spawn(np.random.default_rng(0), np.zeros((0, 2)), 1, region=((0.0, 0.0), (0.05, 0.05)))
