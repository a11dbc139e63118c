"""The paper's claims, measured by running the reference controller in the env.

Every test runs `baselines.ReferencePolicy` from seeded random starts, records each step with
`curve_env.metrics.EpisodeRecorder`, and checks the claim on the robot-steps after the settling
time (`curve_env.metrics.compute`; a robot counts once admitted for half the settling time).
Thresholds are those of issue 4; the measured figures are printed (`pytest -s`).

| claim | measured | threshold |
|---|---|---|
| Proposition 1 | max / mean \\|distance\\| to the assigned curve | 10 mm / 5 mm |
| Proposition 2 | speed error and CV along the curve (uniformly discretized curves) | 10 % / 0.1 |
| speed profile | mean \\|v - v_desired(u)\\| / v_desired(u) | 10 % |
| spacing | min ring gap / u_d after settling; robot-robot contacts over the episode | 0.9 / 0 |
| admission | robots per curve, never above N; messages per admission attempt vs 2n | N1, N2 / 2n |
"""

from __future__ import annotations

import numpy as np
import pytest

from baselines import EPUCK, PAPER, ReferencePolicy
from baselines.presets import get, paper_env_config
from curve_env.curves import available
from curve_env.env import CurveTrackingEnv
from curve_env.metrics import EpisodeRecorder, compute

SETTLE = 30.0
"""settling time [s]"""
PAPER_PROTOCOL = {"protocol": "paper"}
"""The paper's claims are measured with its own admission protocol, Algorithms 1 and 2 (env
`protocol="paper"`; `paper_env_config` sets it too), which fills a curve from empty in seconds.
The env's default, protocol 'safe', fills it 6-11 times slower (README, "Admission you can
trust"): `test_the_default_protocol_needs_no_referee` runs it on every scenario here."""
KINDS = ["circle", "ellipse", "rounded_rectangle", "warehouse_loop", "flower", "peanut"]
"""uniformly discretized built-ins of every kind (parametric, B-spline with a tight bend, implicit)"""


def run(config: dict, seconds: float, seed: int, preset="epuck", settle: float = SETTLE) -> dict:
    """Run one episode; returns the metrics plus per-attempt message counts, curve loads and
    the time [s] at which each curve first held N (None: never)."""
    env = CurveTrackingEnv(max_cycles=round(seconds / config.get("control_dt", 0.05)), **config)
    policy = ReferencePolicy(env, preset)
    recorder = EpisodeRecorder()
    obs, _ = env.reset(seed=seed)
    policy.reset()
    recorder.record(env)
    load_max = np.zeros(len(env.curves), dtype=np.int64)
    loads: list[np.ndarray] = []  # robots admitted to each curve, per step
    closed_at: list[int] = []  # step at which each closed attempt closed
    while env.agents:
        obs, rewards, *_ = env.step(policy(obs))
        recorder.record(env, rewards)
        a = env.record.assigned
        load = np.bincount(a[a >= 0], minlength=len(env.curves))
        load_max = np.maximum(load_max, load)
        loads.append(load)
        closed_at += [env._cycle] * (len(env.admission_attempts) - len(closed_at))
    m = compute(recorder, env, settle=settle)
    attempts = []
    for att, end in zip(env.admission_attempts, closed_at):
        if att.outcome not in ("admitted", "refused"):
            continue
        during = [ld[att.curve] for ld in loads[max(att.start_step - 1, 0):end]]
        attempts.append((att.messages, max(att.n_on_curve, 1), max(during + [att.n_on_curve, 1])))
    m["attempts"] = attempts
    m["load_max"] = load_max.tolist()
    m["capacities"] = env.capacities.tolist()
    dt = env.cfg.control_dt
    m["full_at"] = [next(((i + 1) * dt for i, ld in enumerate(loads) if ld[c] >= cap), None)
                    for c, cap in enumerate(env.capacities.tolist())]
    m["referee_rejected"] = env.message_counters.referee_rejected
    m["rows"] = recorder.rows()
    env.close()
    return m


def report(label: str, m: dict) -> None:
    worst = max((msg / (2 * n) for msg, n, _ in m["attempts"]), default=0.0)
    print(
        f"\n[{label}] admitted={m['admitted']} N={m['capacities']} refused={m['refused']} "
        f"dist mean={1e3 * m['curve_distance_mean']:.2f} mm max={1e3 * m['curve_distance_max']:.2f} mm "
        f"speed mean={m['speed_mean']:.4f} m/s cv={m['speed_cv']:.4f} err={100 * m['speed_error']:.2f}% "
        f"gap/u_d min={m['spacing_min_ratio']:.3f} contacts={m['contacts']} "
        f"min sep={1e3 * m['min_separation']:.1f} mm messages={m['messages_total']} "
        f"max per admission={m['messages_per_admission_max']} (max msgs/2n={worst:.2f}) "
        f"referee rejected={m['referee_rejected']}"
    )


def check_tracking(m: dict, profile: bool = False) -> None:
    assert m["curve_distance_max"] < 0.010, "Proposition 1: a robot left its curve by 10 mm"
    assert m["curve_distance_mean"] < 0.005
    assert m["speed_error"] < 0.10, "Proposition 2: speed not within 10 % of desired"
    if not profile:
        assert m["speed_cv"] < 0.10
    assert m["spacing_min_ratio"] >= 0.9
    assert m["contacts"] == 0


def check_messages(m: dict) -> None:
    """The paper's worst case: at most 2n messages per admission, n robots on the curve."""
    for msgs, n, _ in m["attempts"]:
        assert msgs <= 2 * n, f"an admission took {msgs} messages with n={n} on the curve"


def capacity(curve, **config) -> int:
    return int(CurveTrackingEnv(**{**config, "curves": curve}).capacities[0])


@pytest.mark.parametrize("curve", available())
def test_capacity_is_the_specs_at_every_resolution(curve):
    """Assumption 3, N = L / u_d, from the spec's length: resampling the curve (the paper's 400
    points, or 16) shortens its polyline but never changes N; u_d is the polyline's L_p / N."""
    envs = [CurveTrackingEnv(curves=curve, curve_resolution=r) for r in (0, 16, 64, 400)]
    native = envs[0]
    assert native.capacities[0] == round(native.curves[0].length / native.curves[0].spacing)
    for env in envs:
        assert env.capacities.tolist() == native.capacities.tolist()
        assert env.spacings[0] * env.capacities[0] == pytest.approx(env.curves[0].length)


@pytest.mark.parametrize("spacing", [1e-300, 5e-324, 0.069])
def test_a_spacing_below_two_radii_is_refused(spacing):
    """A tiny positive spacing once overflowed N to -2^63 (issue 15); below 2 robot radii no
    spacing can be held."""
    spec = {"type": "builtin", "name": "circle", "spacing": spacing}
    with pytest.raises(ValueError, match=r"curves\[0\] spacing"):
        CurveTrackingEnv(curves=[spec])
    square = {"type": "polyline", "points": [[0.5, 0.5], [1.5, 0.5], [1.5, 1.0], [0.5, 1.0]]}
    with pytest.raises(ValueError, match="^spacing must be >= 2 robot radii"):
        CurveTrackingEnv(curves=[square], spacing=spacing)
    assert CurveTrackingEnv(curves=[square], spacing=0.07).capacities.tolist() == [42]


def full_curve(curve: str) -> tuple:
    """The full-curve run: (config, seconds, seed, preset, settle)."""
    return {"curves": curve, "n_robots": capacity(curve), **PAPER_PROTOCOL}, 60.0, 7, "epuck", SETTLE


def implicit_run(curve: str) -> tuple:
    return ({"curves": curve, "n_robots": capacity(curve), **PAPER_PROTOCOL}, 60.0, 8,
            get("epuck", law="implicit", name="epuck-implicit"), SETTLE)


def holonomic_paper_run(curve, seed: int) -> tuple:
    """The paper preset's run at its setting (`paper_env_config`), n = N, on `curve` (a name or
    a spec)."""
    cfg = paper_env_config(curves=curve)
    cfg["n_robots"] = capacity(curve, **cfg)
    return cfg, 40.0, seed, "paper", 20.0


def paper_peanut_run() -> tuple:
    cfg, seconds, seed, _, settle = holonomic_paper_run("peanut", 11)
    return cfg, seconds, seed, get("paper", law="implicit"), settle


def join_leave_run() -> tuple:
    cfg = {"curves": "circle", "n_robots": capacity("circle") - 1, **PAPER_PROTOCOL,
           "schedule": [{"t": 30, "add": 1}, {"t": 40, "remove": 1}]}
    return cfg, 75.0, 5, "epuck", 55.0


@pytest.mark.parametrize("curve", KINDS)
def test_tracking_spacing_full_curve(curve):
    """Propositions 1 and 2 and spacing with the curve at capacity (n = N), e-puck, unicycle."""
    cfg, seconds, seed, preset, settle = full_curve(curve)
    n = cfg["n_robots"]
    m = run(cfg, seconds, seed, preset, settle)
    report(f"{curve} n={n}", m)
    assert m["admitted"][curve] == n
    check_tracking(m)
    check_messages(m)


@pytest.mark.parametrize("curve", ["peanut", "warehouse_loop"])
def test_implicit_law(curve):
    """The implicit-curve law (eqs. 2-6) with f the signed distance (the e-puck preset's
    `implicit_field`) on the implicit curve and on the non-convex loop, n = N."""
    cfg, seconds, seed, preset, settle = implicit_run(curve)
    n = cfg["n_robots"]
    m = run(cfg, seconds, seed, preset, settle)
    report(f"implicit law {curve} n={n}", m)
    assert m["admitted"][curve] == n
    check_tracking(m)
    check_messages(m)


WARPED = {"type": "implicit", "name": "warped_circle",
          "expression": "(0.05 + exp(2.5 * (x - 1))) * ((x - 1)**2 + (y - 0.75)**2 - 0.25)"}
"""the circle of radius 0.5 m about (1, 0.75) as the zero set of a field scaled by
0.05 + exp(2.5 (x - 1)): |grad f| varies 10.5-fold along it (0.34 to 3.54); the 0.05 keeps f^2
from a second infimum at x -> -inf (without it a robot starting at the left wall descends into
the wall and stays there, docs/stability.md)"""


def bend_offset(env, speed: float, K: float, field: str) -> float:
    """Mean over the curve of v^2 |kappa| / (2 K |grad f|^2) [m]: the quasi-static offset at
    which the implicit law's attraction -K grad f^2 (stiffness 2 K |grad f|^2 across the curve)
    supplies the centripetal acceleration v^2 kappa (eq. 12 leaves it out: f_t has no normal part)."""
    curve = env.curves[0]
    kappa = np.abs(curve.curvature(curve.arc[:-1]))
    if field == "signed_distance":
        grad2 = np.ones_like(kappa)
    else:
        _, g = env.fields[0].evaluate(curve.vertices)
        grad2 = (g * g).sum(axis=1)
    return float(np.mean(speed**2 * kappa / (2.0 * K * grad2)))


def warped_run(field: str) -> tuple:
    cfg, seconds, seed, _, settle = holonomic_paper_run(WARPED, 11)
    preset = get("paper", law="implicit", implicit_field=field, name=f"paper-{field}")
    return cfg, seconds, seed, preset, settle


def test_paper_law_as_printed_on_a_field_of_varying_slope():
    """The implicit law with the curve's own f (eqs. 2-6 as printed), paper preset, holonomic,
    at the paper rate, n = N, on a curve whose |grad f| varies 10-fold; and the same with the
    signed distance for f. Proposition 1 holds with an offset: each robot rides at
    v^2 kappa / (2 K |grad f|^2) outside the bend, 6 mm where |grad f| = 0.34 (stiffness 23 /s^2)
    against 0.7 mm for the signed distance (|grad f| = 1). The measured mean distance matches
    that offset within 25 % for both fields."""
    env = CurveTrackingEnv(**paper_env_config(curves=WARPED))
    _, g = env.fields[0].evaluate(env.curves[0].vertices)
    slope = np.hypot(g[:, 0], g[:, 1])
    assert slope.max() / slope.min() >= 10.0
    measured = {}
    for field in ("f", "signed_distance"):
        cfg, seconds, seed, preset, settle = warped_run(field)
        n = cfg["n_robots"]
        m = run(cfg, seconds, seed, preset, settle)
        report(f"paper law, {field}, warped circle n={n}", m)
        predicted = bend_offset(env, cfg["desired_speed"], PAPER.K, field)
        print(f"  predicted mean offset {1e3 * predicted:.2f} mm")
        measured[field] = m["curve_distance_mean"]
        assert m["curve_distance_mean"] == pytest.approx(predicted, rel=0.25)
        # the paper protocol's false refusal (issue 14; seed 13 with the signed distance: a
        # reply [1, 0] with 11 of 12 on the curve) may leave one robot out
        assert m["admitted"][WARPED["name"]] >= n - 1
        assert m["speed_error"] < 0.10 and m["speed_cv"] < 0.10
        assert m["spacing_min_ratio"] >= 0.9 and m["contacts"] == 0
        check_messages(m)
    assert measured["f"] > 2.0 * measured["signed_distance"]
    env.close()


def test_paper_law_as_printed_on_the_peanut():
    """The implicit law with the peanut's own f (a Cassini oval, |grad f| from 0.23 at the
    waist to 1.06), paper preset, holonomic, n = N: on the curve within 15 mm (the waist's
    stiffness 2 K |grad f|^2 is 11 /s^2), at the desired speed, spaced, without contacts."""
    cfg, seconds, seed, preset, settle = paper_peanut_run()
    n = cfg["n_robots"]
    m = run(cfg, seconds, seed, preset, settle)
    report(f"paper law, f, peanut n={n}", m)
    assert m["admitted"]["peanut"] == n
    assert m["curve_distance_max"] < 0.015 and m["curve_distance_mean"] < 0.005
    assert m["speed_error"] < 0.10 and m["speed_cv"] < 0.10
    assert m["spacing_min_ratio"] >= 0.9 and m["contacts"] == 0
    check_messages(m)


def station_run() -> tuple:
    cfg = {"curves": "station_loop", "n_robots": 4, "desired_speed": 0.06, **PAPER_PROTOCOL}
    return cfg, 60.0, 3, "epuck", SETTLE


def test_speed_profile_station_loop():
    """With a speed profile (a polyline 4x denser at two stations) the speed follows it.

    desired_speed 0.06 m/s: the profile peaks at 1.65, and 1.65 x 0.08 m/s would exceed the
    e-puck's 0.129 m/s. Few robots (4 of N = 18): constant spacing and a varying speed cannot
    both hold (gaps shrink where robots slow), and the claim is about speed.
    """
    m = run(*station_run())
    report("station_loop profile n=4", m)
    check_tracking(m, profile=True)


HOLONOMIC_RUNS = (("circle", 11), ("warehouse_loop", 12))
"""the holonomic paper preset's curves and seeds"""


def test_holonomic_paper_preset():
    """The paper's preset on point masses (holonomic), 400-point curves, as in Section V.

    The paper's omega = 5 points gives the speed K * 5 * h / b (h = L / 400): 0.26 m/s on the
    circle, 0.39 m/s on the warehouse loop; `paper_env_config` sets the env's desired speed to it
    (with a faster robot config). Control at 200 Hz with 4 substeps: on the env's integrator the
    ring's alternating mode (stiffness 4 K_u) has spectral radius 1.70 at the default 20 Hz and
    1.07 at 50 Hz (8 substeps); at 200 Hz every mode of the linearised law decays
    (docs/stability.md); the paper integrates its law in continuous time.
    """
    for curve, seed in HOLONOMIC_RUNS:
        cfg, seconds, seed, preset, settle = holonomic_paper_run(curve, seed)
        n, speed = cfg["n_robots"], cfg["desired_speed"]
        m = run(cfg, seconds, seed, preset, settle)
        report(f"holonomic paper {curve} n={n} v={speed:.3f} m/s", m)
        assert m["admitted"][curve] == n
        check_tracking(m)
        check_messages(m)


def test_join_and_leave():
    """12 robots on the circle (N = 13); one joins at t = 30 s and fills it, one leaves at 40 s.

    The joiner is admitted through the ring and settles (within 10 mm from 15 s after its
    admission); all robots keep tracking with the same guarantees from 55 s on."""
    cfg, seconds, seed, preset, settle = join_leave_run()
    n = cfg["n_robots"]
    m = run(cfg, seconds, seed, preset, settle)
    rows = m["rows"]
    t = rows.time[rows.step]
    mine = rows.slots == n  # the joiner is robot_<n>
    admitted_at = t[mine & (rows.assigned >= 0)].min()
    late = mine & (t >= admitted_at + 15.0)
    joiner_max = np.abs(rows.distance[late]).max()
    report(f"join/leave circle {n}+1-1", m)
    print(f"  joiner admitted {admitted_at - 30.0:.2f} s after joining, "
          f"max |distance| from 15 s later {1e3 * joiner_max:.2f} mm, alive to {t[mine].max():.1f} s")
    assert t[mine].max() == pytest.approx(75.0), "the random leaver was the joiner: pick another seed"
    assert admitted_at < 45.0
    assert joiner_max < 0.010
    assert m["admitted"]["circle"] == n
    assert m["refused"] == 0
    check_tracking(m)
    check_messages(m)


TWO_CURVES = [
    {"type": "builtin", "name": "circle", "params": {"center": [0.5, 0.75], "radius": 0.35},
     "spacing": 0.43},
    {"type": "builtin", "name": "circle", "params": {"center": [1.5, 0.75], "radius": 0.3},
     "spacing": 0.47},
]
"""two disjoint circles with capacities N1 = 5 and N2 = 4"""


def two_curves_run() -> tuple:
    return {"curves": TWO_CURVES, "n_robots": 12, **PAPER_PROTOCOL}, 60.0, 1, "epuck", 30.0


def test_admission_two_curves():
    """12 robots, capacities 5 and 4: exactly 5 on the preferred curve, 4 on the other, 3 refused;
    never more than N on a curve; every admission within 2n messages."""
    m = run(*two_curves_run())
    report("admission 12 robots, N=(5, 4)", m)
    counts = list(m["admitted"].values())
    assert m["capacities"] == [5, 4]
    assert counts == [5, 4]
    assert m["refused"] == 3
    assert m["load_max"] == [5, 4]
    check_messages(m)
    check_tracking(m)


DEFAULT_PROTOCOL_RUNS = {
    **{curve: (lambda c=curve: full_curve(c)) for curve in KINDS},
    **{f"implicit law {curve}": (lambda c=curve: implicit_run(c)) for curve in ("peanut", "warehouse_loop")},
    **{f"paper law {field}, warped circle": (lambda f=field: warped_run(f))
       for field in ("f", "signed_distance")},
    "paper law f, peanut": paper_peanut_run,
    "station_loop profile": station_run,
    **{f"holonomic paper {curve}": (lambda c=curve, s=seed: holonomic_paper_run(c, s))
       for curve, seed in HOLONOMIC_RUNS},
    "join and leave": join_leave_run,
    "two curves": two_curves_run,
}
"""every run above, by the claims table's row names"""


@pytest.mark.parametrize("name", list(DEFAULT_PROTOCOL_RUNS))
def test_the_default_protocol_needs_no_referee(name):
    """Each run above with the env's default protocol ('safe') instead of the paper's, referee
    on (the default): the referee never has to turn a grant into a refusal -- the protocol alone
    keeps every curve at N (issue 14) -- and every admission takes at most 2n messages. The
    claims' thresholds are checked with the paper's protocol (`PAPER_PROTOCOL`): the safe one
    fills a curve later than these runs' settling times; printed here are the robots admitted
    and when each curve first held N."""
    cfg, seconds, seed, preset, settle = DEFAULT_PROTOCOL_RUNS[name]()
    cfg = {key: value for key, value in cfg.items() if key != "protocol"}
    assert CurveTrackingEnv(**cfg).cfg.protocol == "safe"
    m = run(cfg, seconds, seed, preset, settle)
    full = ", ".join("-" if t is None else f"{t:.1f} s" for t in m["full_at"])
    print(f"\n[default protocol, {name}] admitted={m['admitted']} N={m['capacities']} "
          f"not admitted={m['refused']} refusals={m['refusals']} full at {full} "
          f"referee overrides={m['referee_rejected']}")
    assert m["referee_rejected"] == 0
    assert sum(m["admitted"].values()) > 0
    check_messages(m)


CLEAR_TIME = 5.0
"""time a refused robot has to move `clear_distance` (0.2 m) away from the curves [s]"""


def test_refused_robots_wait_clear_and_a_leaver_frees_a_slot():
    """Refused robots wait clear of both (full) curves, stopped; when an admitted robot of the
    preferred curve leaves at 40 s, a waiting robot takes its place (it retries every 20 s).
    A robot waits from CLEAR_TIME after its last refusal until it retries (`retry_after`); while
    it retries it approaches a curve again to ask."""
    env = CurveTrackingEnv(curves=TWO_CURVES, n_robots=12, max_cycles=round(75.0 / 0.05))
    policy = ReferencePolicy(env)
    obs, _ = env.reset(seed=1)
    policy.reset()
    removed, closest, refill = None, np.inf, None
    refused_at, seen, n_waited = np.full(env.cfg.max_robots, -np.inf), 0, 0
    while env.agents:
        obs, *_ = env.step(policy(obs))
        rec = env.record
        counts = np.bincount(rec.assigned[rec.assigned >= 0], minlength=2)
        assert np.all(counts <= env.capacities)
        if removed is None and rec.time >= 40.0:
            removed = min(a for a, c in env.assigned.items() if c == 0)
            env.remove_robots([removed])
        if removed is not None and refill is None and counts[0] == 5 and rec.time > 40.1:
            refill = rec.time
        attempts = env.admission_attempts
        for att in attempts[seen:]:
            if att.outcome == "refused":
                refused_at[att.uid_k] = rec.time
        seen = len(attempts)
        since = rec.time - refused_at[rec.slots]
        everywhere = env._bus.refused[rec.slots].all(axis=1)
        waiting = ((rec.assigned < 0) & everywhere & (since >= CLEAR_TIME)
                   & (since < EPUCK.retry_after))
        if waiting.any():
            n_waited += 1
            d = np.stack([np.abs(c.project(rec.position[waiting]).distance) for c in env.curves])
            closest = min(closest, float(d.min()))
    rec = env.record
    waiting = rec.assigned < 0
    speed = np.hypot(*rec.velocity[waiting].T)
    print(f"\n[leaver] refused robots, while waiting, never closer than {1e3 * closest:.0f} mm to "
          "a curve; "
          f"{removed} left at 40 s, curve refilled at {refill:.1f} s; final waiting speeds "
          f"{np.round(speed, 3).tolist()} m/s")
    assert n_waited > 100 and closest >= 0.1
    assert refill is not None and refill < 40.0 + EPUCK.retry_after + 10.0
    assert np.bincount(rec.assigned[rec.assigned >= 0], minlength=2).tolist() == [5, 4]
    assert waiting.sum() == 2
    env.close()
