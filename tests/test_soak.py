"""The soak script's checks, short enough for CI (`python -m benchmarks.soak` runs them long)."""

from __future__ import annotations

import pytest

from benchmarks import soak


def test_short_physics_soak_holds_the_invariants():
    worst = soak.physics_soak(steps=600, seed=0)
    assert worst["nan"] == 0 and worst["outside"] == 0
    assert worst["overlap_m"] <= 0.005 and worst["wall_m"] <= 0.002


def test_short_memory_soak_and_close_twice():
    grown = soak.memory_soak(resets=200, steps=500, frames=100)
    assert grown["resets_steps_growth_mib"] < 20 and grown["frames_growth_mib"] < 10


def test_subproc_workers_survive():
    pytest.importorskip("stable_baselines3")
    assert soak.worker_soak(workers=2, steps=200)["worker_deaths"] == 0


def test_determinism_across_processes_with_joins_and_leaves():
    assert soak.determinism(steps=300)
