"""The throughput benchmark's building blocks run and measure what they name (no timings asserted)."""

import math

import pytest

from benchmarks import throughput


def test_phase_split_covers_every_phase_of_the_step():
    step, split = throughput.phase_split(10, 5)
    assert set(split) == set(throughput.PHASES) | {"glue"}
    # every wrapped phase ran (a renamed env function would leave its timer at 0 or raise),
    # but the projection before the bus: the benchmark's actions send no messages, so the
    # fused call projects (`throughput.PHASES`)
    assert split["projection"] == 0.0, split
    assert all(split[p] > 0 for p in throughput.PHASES if p != "projection"), split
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

    assert batched.vec_env_rate(2, quick=True, budget=(3, 1)) > 0
    assert batched.env_rate(2, quick=True, budget=(3, 1)) > 0
    assert batched.reference_rate(2, quick=True, budget=(3, 1)) > 0


def test_batched_env_benchmark_measures_every_part():
    """The batched env's benchmark runs both settings and splits the step into its parts."""
    from benchmarks import batched_env

    for config, policy in ((batched_env.ADMISSION, True), (batched_env.MOTION_ONLY, False)):
        r = batched_env.run(config, 2, steps=3, warmup=1, policy=policy)
        assert r["rate"] > 0 and set(r["split"]) == {*batched_env.PARTS, "rest of step"}
        assert (r["split"]["policy"] > 0) == policy and r["split"]["physics"] > 0
    assert r["sent"] == 0  # motion only: no message


def test_phase_split_of_the_disc_backend_covers_every_phase():
    """Every phase is timed; the disc world reads its state inside `drive` (physics), and
    the fused call projects on these steps without messages."""
    _, split = throughput.phase_split(10, 5, physics="disc")
    assert all(split[p] > 0 for p in throughput.PHASES if p not in ("state", "projection")), split
    assert split["state"] == 0.0 and split["projection"] == 0.0  # no separate read or projection
    assert throughput.make_env(2, physics="disc").unwrapped.cfg.physics == "disc"


def test_target_rows_judge_issue_13s_single_env_targets():
    """Each target row compares the figure it names with its goal: met exactly at the goal."""
    figures = {"pymunk_mpe2_10": 12.0, "disc_mpe2_10": 39.9, "pymunk_100": 999.0,
               "disc_100": 1000.0, "pymunk_1000": 83.0, "disc_1000": 95.0}
    rows = {name: (value, ok) for name, value, ok in throughput.target_rows(figures)}
    assert rows == {"n = 10 pymunk >= 12x mpe2 N = 10": (12.0, True),
                    "n = 10 disc >= 40x mpe2 N = 10": (39.9, False),
                    "n = 100 pymunk steps/s >= 1,000": (999.0, False),
                    "n = 100 disc steps/s >= 1,000": (1000.0, True),
                    "n = 1000 pymunk steps/s >= 90": (83.0, False),
                    "n = 1000 disc steps/s >= 90": (95.0, True)}
    without_mpe2 = {k: v for k, v in figures.items() if "mpe2" not in k}
    assert len(throughput.target_rows(without_mpe2)) == 4


def test_vmas_peer_steps_navigation():
    pytest.importorskip("vmas")
    from benchmarks.vmas_peer import VmasNavigation

    peer = VmasNavigation(n_envs=4, n_agents=3, pool=2)
    rate = peer.agent_steps_per_s(3)
    assert rate > 0 and peer._i == 3
