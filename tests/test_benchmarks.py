"""The throughput benchmark's building blocks run and measure what they name (no timings asserted)."""

import importlib.util
import math

import pytest

from benchmarks import throughput


def test_phase_split_covers_every_phase_of_the_step():
    step, split = throughput.phase_split(10, 5)
    assert set(split) == set(throughput.PHASES) | {"glue"}
    # every wrapped phase ran (a renamed env function would leave its timer at 0 or raise)
    assert all(split[p] > 0 for p in throughput.PHASES), split
    assert step > 0


def test_runner_rates_and_pymunk_floor_are_positive():
    plain, ref = throughput.paired_rates(10, 3, 1)
    assert plain > 0 and ref > 0
    floor = throughput.pymunk_floor(10, 3)
    assert 0 < floor < 1.0


def test_mpe2_ratio_runs_side_by_side():
    pytest.importorskip("mpe2")
    mpe, ours, ratio = throughput.mpe2_ratio(3, 5, 1)
    assert mpe > 0 and ours > 0 and math.isclose(ratio, ours / mpe)


def test_batched_rate_is_measured():
    pytest.importorskip("stable_baselines3")
    from benchmarks import batched

    assert batched.vec_env_rate(2, quick=True) > 0


def test_batched_env_benchmark_measures_every_part():
    """The batched env's benchmark runs both settings and splits the step into its parts."""
    from benchmarks import batched_env

    for config, policy in ((batched_env.ADMISSION, True), (batched_env.MOTION_ONLY, False)):
        r = batched_env.run(config, 2, steps=3, warmup=1, policy=policy)
        assert r["rate"] > 0 and set(r["split"]) == {*batched_env.PARTS, "rest of step"}
        assert (r["split"]["policy"] > 0) == policy and r["split"]["physics"] > 0
    assert r["sent"] == 0  # motion only: no message


def test_batched_env_benchmark_yardstick_runs_the_old_batched_sim():
    """The BatchedSim row measures where curve_env.batched exists and says so where not."""
    from benchmarks import batched_env

    rate = batched_env.batched_sim_rate(2, steps=3, warmup=1)
    if importlib.util.find_spec("curve_env.batched") is None:
        assert rate is None
    else:
        assert rate > 0


def test_phase_split_of_the_disc_backend_covers_every_phase():
    _, split = throughput.phase_split(10, 5, physics="disc")
    assert all(split[p] > 0 for p in throughput.PHASES), split
    assert throughput.make_env(2, physics="disc").unwrapped.cfg.physics == "disc"
