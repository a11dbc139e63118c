"""curve_env.batched_env: joiners that find no clear pose wait, arena by arena, as in the single env."""

from __future__ import annotations

import pytest

from curve_env.scenario import CurveTask
from tests.test_batched_env import CONFIGS, run_both


@pytest.mark.parametrize("physics", ["pymunk", "disc"])
def test_waiting_joiners_are_placed_as_in_the_single_env(physics, monkeypatch):
    """A spawn that places one robot per call at most (after the episode's start) leaves
    scheduled joiners waiting over several steps; every arena stays bitwise its single env
    (the batched env skips the schedules only on steps where no arena has anything due)."""
    spawn = CurveTask.spawn
    waited = []

    def one_at_a_time(self, rng, placed, k, region=None):
        if len(placed) and k > 1:
            waited.append(k)
            k = 1
        return spawn(self, rng, placed, k, region)

    monkeypatch.setattr(CurveTask, "spawn", one_at_a_time)
    cfg = {**CONFIGS["two_curves_schedule"], "physics": physics, "max_cycles": 160}
    run_both(cfg, 2, seed=3, noise=False)
    assert len(waited) >= 4  # the joiners waited and were placed over several steps
