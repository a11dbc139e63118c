"""Unit tests of the reference controller: the laws on synthetic observations, the presets, the
admission protocol (Algorithms 1 and 2) message by message, and the policy's contract."""

from __future__ import annotations

import numpy as np
import pytest

from baselines import EPUCK, PAPER, Preset, ReferencePolicy
from baselines import controller as law
from baselines.admission import (
    APPROACH,
    BACKOFF_FACTORS,
    BUSY_GIVE_UP,
    CHAIN_MEMORY,
    CLEAR,
    HOLD,
    SLIDE,
    STOP,
    TRACK,
    RobotProtocol,
    View,
    backoff_slot,
)
from baselines.presets import get, paper_env_config, radio_bound
from curve_env.env import CurveTrackingEnv
from curve_env.robot import RobotParams
from curve_env.spaces import MsgType

ARC = np.array([0.02, 0.05, 0.1, 0.2])
ROBOT = RobotParams()


def straight(n: int = 1, offset: float = 0.0):
    """Robot at (0, -offset) below the x axis travelled in +x: closest point, preview points."""
    cp = np.tile([0.0, offset], (n, 1))
    preview = np.stack([np.tile([a, offset], (n, 1)) for a in ARC], axis=1)
    return cp, preview


# ---------------------------------------------------------------------- laws
def test_carrot_interpolates_along_the_preview_polyline():
    cp, preview = straight(3, offset=0.01)
    g = law.carrot(cp, preview, ARC, np.array([0.0, 0.035, 0.3]))
    np.testing.assert_allclose(g, [[0.0, 0.01], [0.035, 0.01], [0.3, 0.01]])


def test_lookahead_units():
    d = np.array([0.08, 0.04])
    np.testing.assert_allclose(law.lookahead_arc(1.0, "speed", 90.0, 15.0, d, 0.08, None),
                               d * 15.0 / 90.0)
    np.testing.assert_allclose(law.lookahead_arc(0.03, "m", 90.0, 15.0, d, 0.08, None), 0.03)
    # 5 points of 8 mm, half as dense where the profile asks for half the speed
    np.testing.assert_allclose(law.lookahead_arc(5, "points", 100.0, 15.0, d, 0.08,
                                                 np.array([0.008, 0.008])), [0.04, 0.02])
    with pytest.raises(ValueError, match="unit"):
        law.lookahead_arc(1.0, "furlongs", 1.0, 1.0, d, 0.08, None)


def test_parametric_law_on_the_curve_moves_at_the_desired_speed():
    """Velocity form on a straight curve: x' = K ds / b = desired, no normal component."""
    cp, preview = straight()
    ds = law.lookahead_arc(1.0, "speed", EPUCK.K, EPUCK.b, np.array([0.08]), 0.08, None)
    V = law.to_velocity(law.parametric_attraction(EPUCK.K, cp, preview, ARC, ds), EPUCK.b)
    np.testing.assert_allclose(V, [[0.08, 0.0]], atol=1e-12)


def test_parametric_law_attracts_to_the_curve():
    cp, preview = straight(offset=0.05)  # curve 5 cm to the left
    V = law.parametric_attraction(90.0, cp, preview, ARC, np.array([0.0133]))
    assert V[0, 1] == pytest.approx(90.0 * 0.05)
    assert V[0, 0] > 0.0


def test_paper_acceleration_law_steady_speed_is_omega_over_b():
    """Eq. 20: on the curve x'' = f_t - b x' -> 0 at x' = K ds / b."""
    cp, preview = straight()
    F = law.parametric_attraction(PAPER.K, cp, preview, ARC, np.array([0.039]))
    v_ss = np.array([[PAPER.K * 0.039 / PAPER.b, 0.0]])
    np.testing.assert_allclose(law.to_acceleration(F, PAPER.b, v_ss), 0.0, atol=1e-12)


@pytest.mark.parametrize("d, side", [(0.1, 1.0), (-0.1, -1.0)])
def test_implicit_law_signed_distance_gradient_and_rotated_tangent(d, side):
    """Circle of radius 1 about the origin, counter-clockwise, robot on the +x axis, f = the
    signed distance d (grad d = the outward normal).

    In the robot's frame (heading +y, the tangent): outside (f > 0) the curve is to the left."""
    # robot at (1 + d, 0) facing +y; frame x = +y world, y = -x world
    cp = np.array([[0.0, d]])  # closest point (1, 0) is at world (-d, 0): robot frame (0, d)
    tangent = np.array([[1.0, 0.0]])
    grad = law.outward_normal(np.array([d]), cp, tangent)
    np.testing.assert_allclose(grad, [[0.0, -1.0]])
    F = law.implicit_attraction(100.0, np.array([1.2]), np.array([d]), grad, np.array([1.0]))
    np.testing.assert_allclose(F[0], [1.2, 2.0 * 100.0 * d])  # -K grad f^2 = 2 K f n_in
    assert np.sign(F[0, 1]) == side


@pytest.mark.parametrize("x", [(1.3, 0.2), (0.4, -0.5), (-0.2, 0.9), (1.0, 0.0)])
def test_implicit_law_is_the_printed_one(x):
    """Eqs. 2-6 written out for f = x^2 + y^2 - 1 (> 0 outside): -K grad f^2 and f_t = omega
    R_theta (-grad f^2 / |grad f^2|), theta = -pi/2 if f > 0 else +pi/2 (eq. 6 on the curve)."""
    p = np.array(x, dtype=np.float64)
    f = p @ p - 1.0
    g = 2.0 * p
    K, omega = 100.0, 0.7
    if f != 0.0:
        theta = -np.pi / 2 if f > 0 else np.pi / 2
        R = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
        grad_f2 = 2.0 * f * g
        f_t = omega * R @ (-grad_f2 / np.linalg.norm(grad_f2))
    else:  # x_p just outside on the normal: -grad f^2 / |.| -> -g / |g|, theta = -pi/2
        f_t = omega * np.array([[0.0, 1.0], [-1.0, 0.0]]) @ (-g / np.linalg.norm(g))
    expected = -K * 2.0 * f * g + f_t
    F = law.implicit_attraction(K, np.array([omega]), np.array([f]), g[None], np.array([1.0]))
    np.testing.assert_allclose(F[0], expected, atol=1e-12)
    # counter-clockwise: at (1, 0) f_t points along +y (Fig. 1); clockwise curves get -omega
    F_cw = law.implicit_attraction(K, np.array([omega]), np.array([f]), g[None], np.array([-1.0]))
    np.testing.assert_allclose(F_cw[0], -K * 2.0 * f * g - f_t, atol=1e-12)


def test_implicit_law_at_a_critical_point_has_no_tangential_term():
    F = law.implicit_attraction(100.0, np.array([1.0]), np.array([-1.0]), np.zeros((1, 2)),
                                np.array([1.0]))
    np.testing.assert_array_equal(F, [[0.0, 0.0]])


def test_implicit_field_observation():
    """The observation's implicit_f, implicit_grad are the implicit target curve's own f (> 0
    outside) and grad f in the robot frame; zero for other kinds of curve."""
    env = CurveTrackingEnv(curves=["peanut", "circle"], n_robots=6, curve_resolution=400)
    obs, _ = env.reset(seed=3)
    L, field = env.layout, env.fields[0]
    assert env.fields[1] is None and field.sign == 1.0
    st = env._world.state()
    seen = set()
    for name, o in obs.items():
        slot = env._slot_of[name]
        target = round(float(o[L["status"]][2]))
        f, g = field.evaluate(st.position[slot][None])
        seen.add(target)
        if target != 0:
            assert o[L["implicit_f"]][0] == 0.0 and not o[L["implicit_grad"]].any()
            continue
        np.testing.assert_allclose(o[L["implicit_f"]][0], f[0], rtol=1e-6)
        c, s = np.cos(st.heading[slot]), np.sin(st.heading[slot])
        np.testing.assert_allclose(o[L["implicit_grad"]], [c * g[0, 0] + s * g[0, 1],
                                                           -s * g[0, 0] + c * g[0, 1]], rtol=1e-5)
        assert np.sign(f[0]) == np.sign(o[L["curve_distance"]][0])
    assert seen == {0, 1}
    # a field written with the other sign convention (f > 0 inside) is turned to the paper's
    flipped = CurveTrackingEnv(curves=[{"type": "implicit",
                                        "expression": "0.09 - (x - 1)**2 - (y - 0.75)**2"}])
    outside = np.array([[1.5, 0.75]])
    assert flipped.fields[0].sign == -1.0 and flipped.fields[0].evaluate(outside)[0][0] > 0.0


def neighbours(*rel, k: int = 6) -> np.ndarray:
    nb = np.zeros((1, k, 8))
    nb[..., 5:7] = -1.0
    for i, (x, y) in enumerate(rel):
        nb[0, i, :3] = (1.0, x, y)
        nb[0, i, 5] = 10 + i
    return nb


def test_repulsion_inside_the_safety_distance_only():
    f = law.repulsion(500.0, 0.1, neighbours((0.08, 0.0), (0.0, 0.3)))
    np.testing.assert_allclose(f, [[-500.0 * 0.02, 0.0]])
    assert np.all(law.repulsion(500.0, 0.1, neighbours()) == 0.0)


def test_spacing_force_along_the_tangent():
    t = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    gaps = np.array([[0.2, 1.0], [1.0, 0.15], [0.2, 1.0]])
    f = law.spacing_force(50.0, np.full(3, 0.25), gaps, t, np.array([True, True, False]))
    np.testing.assert_allclose(f, [[-2.5, 0.0], [5.0, 0.0], [0.0, 0.0]])


def test_standoff_attraction_stops_short_of_the_curve():
    # robot 0.3 m outside; curve to the left; standoff 0.15 m -> move 0.15 m to the left
    F = law.standoff_attraction(1.0, np.array([0.3]), np.array([[0.0, 0.3]]),
                                np.array([[1.0, 0.0]]), 0.15)
    np.testing.assert_allclose(F, [[0.0, 0.15]], atol=1e-12)
    # inside by 0.05 m, curve to the right: back off 0.1 m further inside
    F = law.standoff_attraction(1.0, np.array([-0.05]), np.array([[0.0, -0.05]]),
                                np.array([[1.0, 0.0]]), 0.15)
    np.testing.assert_allclose(F, [[0.0, 0.1]], atol=1e-12)


def test_unicycle_feedback_linearization():
    cmd = law.unicycle_command(np.array([[0.05, 0.0], [0.0, 0.01]]), 0.02, None, None, ROBOT)
    np.testing.assert_allclose(cmd[0], [0.05 / ROBOT.max_speed, 0.0])
    np.testing.assert_allclose(cmd[1], [0.0, 0.5 / ROBOT.max_omega])  # omega = V_y / l
    # beyond the wheel limit: scaled into it with v : omega kept
    big = law.unicycle_command(np.array([[1.0, 0.05]]), 0.02, None, None, ROBOT)
    v, w = big[0, 0] * ROBOT.max_speed, big[0, 1] * ROBOT.max_omega
    assert abs(v) + abs(w) * ROBOT.axle_length / 2 == pytest.approx(ROBOT.max_speed)
    assert w / v == pytest.approx(0.05 / 0.02 / 1.0)
    # on a curve of curvature 4 /m, the feed-forward turn rate is kappa * v
    ff = law.unicycle_command(np.array([[0.08, 0.0]]), 0.02, np.array([4.0]),
                              np.array([[1.0, 0.0]]), ROBOT)
    assert ff[0, 1] * ROBOT.max_omega == pytest.approx(4.0 * 0.08)


def test_holonomic_command_clips_the_norm():
    cmd = law.holonomic_command(np.array([[3.0, 4.0], [0.2, 0.0]]), ROBOT)
    np.testing.assert_allclose(cmd, [[0.6, 0.8], [0.1, 0.0]])


# ---------------------------------------------------------------------- presets
def test_presets():
    assert (PAPER.K, PAPER.K_u, PAPER.K_r, PAPER.b, PAPER.omega, PAPER.omega_unit) == (
        100.0, 500.0, 500.0, 15.0, 5.0, "points")
    assert PAPER.dynamics == "acceleration" and EPUCK.dynamics == "velocity"
    assert get("epuck") is EPUCK and get(PAPER) is PAPER
    assert get("epuck", K=60.0).K == 60.0
    with pytest.raises(ValueError, match="unknown preset"):
        get("fast")
    with pytest.raises(ValueError, match="law"):
        Preset(law="spline")
    with pytest.raises(ValueError, match="implicit_field"):
        Preset(implicit_field="distance")
    assert PAPER.implicit_field == "f"
    with pytest.raises(ValueError, match="Preset.b"):
        Preset(b=0.0)
    with pytest.raises(ValueError, match="Preset.K"):
        Preset(K=float("nan"))


def test_paper_env_config():
    cfg = paper_env_config(curves="circle", n_robots=5)
    env = CurveTrackingEnv(**cfg)
    h = env.curves[0].length / 400
    assert len(env.curves[0].vertices) == 400
    assert cfg["desired_speed"] == pytest.approx(100.0 * 5 * h / 15.0)  # 0.26 m/s
    assert env.cfg.actuation == "holonomic"
    assert (env.cfg.control_dt, env.cfg.substeps) == (0.005, 4)  # docs/stability.md
    assert env.cfg.robot.max_speed >= cfg["desired_speed"]
    assert paper_env_config(curves="circle", control_dt=0.01)["control_dt"] == 0.01


def test_paper_rate_is_the_stable_one_on_the_envs_integrator():
    """docs/stability.md: the discrete map is the World's, the ring mode's radius is 1.70 at
    20 Hz and 1.07 at 50 Hz, and paper_env_config runs at the rate where every mode decays."""
    from benchmarks import stability as st

    for dt, s in ((0.02, 8), (0.005, 4)):
        np.testing.assert_allclose(st.measured_coefficients(dt, s),
                                   (dt, st.hold_factor(s) * dt * dt, dt), rtol=1e-6)
    ring = 4.0 * PAPER.K_u
    assert st.spectral_radius(ring, PAPER.b, 0.05, 16) == pytest.approx(1.705, abs=1e-3)
    assert st.spectral_radius(ring, PAPER.b, 0.02, 8) == pytest.approx(1.072, abs=1e-3)
    assert st.critical_dt(ring, PAPER.b, 8) == pytest.approx(0.01333, abs=1e-5)
    cfg = paper_env_config(curves="circle")
    assert st.chosen_rate() == (cfg["control_dt"], cfg["substeps"])
    for k in st.modes().values():
        assert st.spectral_radius(k, PAPER.b, cfg["control_dt"], cfg["substeps"]) < 1.0
        # the closed form agrees with the eigenvalues on both sides of the edge
        crit = st.critical_dt(k, PAPER.b, cfg["substeps"])
        assert st.spectral_radius(k, PAPER.b, 0.99 * crit, cfg["substeps"]) < 1.0
        assert st.spectral_radius(k, PAPER.b, 1.01 * crit, cfg["substeps"]) > 1.0


# ---------------------------------------------------------------------- protocol
U_D = 0.25


def view(uid=0, admitted=True, gaps=(0.25, 0.25), ring=(1, 2), distance=0.0, nb=(), inbox=(),
         obs_target=0, curves=None, curve_point=(0.0, 0.1), tangent=(1.0, 0.0),
         curvature=0.0) -> View:
    """A robot on curve 0 (if admitted) with neighbour slots nb = [(uid, x, y, curve, admitted)];
    its closest curve point and the tangent there (robot frame)."""
    slots = np.zeros((6, 8))
    slots[:, 5:7] = -1.0
    for i, (u, x, y, c, a) in enumerate(nb):
        slots[i] = (1.0, x, y, 0.0, 0.0, u, c, a)
    box = np.zeros((4, 7))
    for i, (kind, sender, k, j, b0, b1) in enumerate(inbox):
        box[i] = (1.0, int(kind), sender, k, j, b0, b1)
    if curves is None:
        curves = np.array([[1.0, distance, 0.0, 1.0, 0.0], [1.0, 0.5, 0.0, -1.0, 0.0]])
    return View(uid=uid, admitted=admitted, assigned=0 if admitted else -1, obs_target=obs_target,
                distance=distance, spacing=U_D, ring_gap=np.asarray(gaps, dtype=float),
                ring_uid=np.asarray(ring), neighbours=slots, curves=np.asarray(curves), inbox=box,
                curve_point=np.asarray(curve_point, dtype=float),
                tangent=np.asarray(tangent, dtype=float), curvature=curvature)


ALG = get("paper", protocol="paper")
"""Algorithms 1 and 2 as printed"""
SHORT = get("epuck", protocol="short")
H = radio_bound(0.05, 0)
"""h of these robots (control_dt 0.05 s, a radio without delay: `Preset.hop_timeout` None)"""


def proto(preset=EPUCK, n_curves=2) -> RobotProtocol:
    """A robot's protocol memory, admitted before the test begins if the view says so (a
    newcomer's lock is tested on its own)."""
    return RobotProtocol(preset, n_curves, claim_tolerance=0.05, control_dt=0.05,
                         capacities=(3,) * n_curves, comm_radius=0.5, was_admitted=True)


def msg(d):
    m = d.message
    return (m.type, m.to, m.uid_k, m.uid_j, m.b0, m.b1)


def test_algorithm_1_grants_when_both_gaps_are_free_and_reserves():
    p = proto(ALG)
    d = p.step(view(uid=5, gaps=(0.4, 0.4), inbox=[(MsgType.REQUEST, 9, 9, -1, 0, 0)]), 0.0)
    assert d.mode == TRACK
    assert msg(d) == (MsgType.REPLY, 9, 9, 5, True, True)
    # the reservation counts u_d against the gaps: a second request goes round the ring
    d = p.step(view(uid=5, gaps=(0.4, 0.4), inbox=[(MsgType.REQUEST, 8, 8, -1, 0, 0)]), 0.05)
    assert msg(d) == (MsgType.RING, 1, 8, 5, False, False)


def test_algorithm_1_forwards_along_the_ring_and_answers_when_it_returns():
    p = proto(ALG)
    d = p.step(view(uid=5, gaps=(0.6, 0.25), inbox=[(MsgType.REQUEST, 9, 9, -1, 0, 0)]), 0.0)
    assert msg(d) == (MsgType.RING, 1, 9, 5, False, False)
    d = p.step(view(uid=5, inbox=[(MsgType.RING, 2, 9, 5, 1, 0)]), 0.5)
    assert msg(d) == (MsgType.REPLY, 9, 9, 5, True, True)
    d = p.step(view(uid=5, inbox=[(MsgType.RING, 2, 7, 5, 0, 0)]), 0.6)
    assert msg(d) == (MsgType.REPLY, 7, 7, 5, True, False)


def test_short_protocol_grants_on_either_free_gap():
    d = proto(SHORT).step(view(uid=5, gaps=(0.6, 0.25), inbox=[(MsgType.REQUEST, 9, 9, -1, 0, 0)]),
                          0.0)
    assert msg(d) == (MsgType.REPLY, 9, 9, 5, True, True)


def test_algorithm_1_alone_and_not_on_the_curve():
    # alone on a curve with N = 1: its gap L = u_d is not free, nobody to ask -> refuse
    d = proto(ALG).step(view(uid=5, gaps=(U_D, U_D), ring=(-1, -1),
                               inbox=[(MsgType.REQUEST, 9, 9, -1, 0, 0)]), 0.0)
    assert msg(d) == (MsgType.REPLY, 9, 9, 5, True, False)
    d = proto().step(view(uid=5, distance=0.1, gaps=(1.0, 1.0),
                          inbox=[(MsgType.REQUEST, 9, 9, -1, 0, 0)]), 0.0)
    assert msg(d) == (MsgType.REPLY, 9, 9, 5, False, False)


def test_algorithm_2():
    p = proto(ALG)
    # gap ahead not free: pass on with m = 0
    d = p.step(view(uid=3, gaps=(0.25, 0.25), ring=(4, 2), inbox=[(MsgType.RING, 2, 9, 5, 0, 0)]), 0.0)
    assert msg(d) == (MsgType.RING, 4, 9, 5, False, False)
    # the same message again (the ring changed under it): dropped
    d = p.step(view(uid=3, gaps=(0.25, 0.25), ring=(4, 2), inbox=[(MsgType.RING, 2, 9, 5, 0, 0)]), 0.1)
    assert d.message.type == MsgType.NONE
    # m = 1 goes back to the robot behind
    d = p.step(view(uid=3, ring=(4, 2), inbox=[(MsgType.RING, 4, 8, 5, 1, 0)]), 0.2)
    assert msg(d) == (MsgType.RING, 2, 8, 5, True, False)
    # free gap ahead: turn back with m = 1
    q = proto(ALG)
    d = q.step(view(uid=3, gaps=(0.6, 0.25), ring=(4, 2), inbox=[(MsgType.RING, 2, 9, 5, 0, 0)]), 0.0)
    assert msg(d) == (MsgType.RING, 2, 9, 5, True, False)
    assert len(q.reservations) == 1


def test_short_protocol_returns_straight_to_j_in_sight():
    p = proto(SHORT)
    d = p.step(view(uid=3, gaps=(0.6, 0.25), ring=(4, 2), nb=[(5, 0.2, 0.0, 0, 1)],
                    inbox=[(MsgType.RING, 2, 9, 5, 0, 0)]), 0.0)
    assert msg(d) == (MsgType.RING, 5, 9, 5, True, False)


def test_one_message_per_step_the_rest_queued():
    p = proto(ALG)
    inbox = [(MsgType.REQUEST, 9, 9, -1, 0, 0), (MsgType.REQUEST, 8, 8, -1, 0, 0)]
    d1 = p.step(view(uid=5, gaps=(0.25, 0.25), inbox=inbox), 0.0)
    d2 = p.step(view(uid=5, gaps=(0.25, 0.25)), 0.05)
    d3 = p.step(view(uid=5, gaps=(0.25, 0.25)), 0.1)
    assert [msg(d)[:3] for d in (d1, d2)] == [(MsgType.RING, 1, 9), (MsgType.RING, 1, 8)]
    assert d3.message.type == MsgType.NONE


def test_requester_claims_an_empty_curve():
    p = proto()
    d = p.step(view(uid=7, admitted=False, distance=0.01, ring=(-1, -1)), 0.0)
    assert (d.target, d.message.type, d.mode) == (0, MsgType.CLAIM, APPROACH)
    far = proto().step(view(uid=7, admitted=False, distance=0.3, ring=(-1, -1)), 0.0)
    assert (far.message.type, far.mode) == (MsgType.NONE, APPROACH)


def test_requester_requests_waits_and_tries_the_next_curve_when_refused():
    p = proto()
    nb = [(4, 0.3, 0.1, 0, 1)]
    d = p.step(view(uid=7, admitted=False, distance=0.15, nb=nb), 0.0)
    assert msg(d) == (MsgType.REQUEST, 4, 7, -1, False, False) and d.mode == HOLD
    d = p.step(view(uid=7, admitted=False, distance=0.15, nb=nb), 0.05)
    assert d.message.type == MsgType.NONE and d.mode == HOLD  # waiting for the reply
    d = p.step(view(uid=7, admitted=False, distance=0.15, nb=nb,
                    inbox=[(MsgType.REPLY, 4, 7, 4, 1, 0)]), 0.1)
    assert d.target == 1 and p.refused == {0: 0.1}
    # refused by the second curve too: move clear of all curves, then stop; retry later
    p.refused[1] = 0.2
    d = p.step(view(uid=7, admitted=False, obs_target=1), 0.3)
    assert (d.target, d.mode) == (-1, CLEAR)
    clear = np.array([[1.0, 0.3, 0.0, 1.0, 1.0], [1.0, -0.4, 1.0, 0.0, 1.0]])
    d = p.step(view(uid=7, admitted=False, obs_target=1, curves=clear), 0.4)
    assert d.mode == STOP
    d = p.step(view(uid=7, admitted=False, obs_target=0, distance=0.3, curves=clear),
               0.3 + EPUCK.retry_after)
    assert d.target == 0


def test_requester_asks_again_after_a_timeout():
    p = proto()
    nb = [(4, 0.3, 0.1, 0, 1)]
    p.step(view(uid=7, admitted=False, distance=0.15, nb=nb), 0.0)
    d = p.step(view(uid=7, admitted=False, distance=0.15, nb=nb), EPUCK.reply_timeout + 0.1)
    assert msg(d)[:2] == (MsgType.REQUEST, 4)


def test_reservation_released_when_the_newcomer_is_a_ring_neighbour():
    p = proto(ALG)
    p.step(view(uid=5, gaps=(0.6, 0.6), inbox=[(MsgType.REQUEST, 9, 9, -1, 0, 0)]), 0.0)
    assert len(p.reservations) == 1
    p.step(view(uid=5, gaps=(0.6, 0.3), ring=(1, 9)), 0.5)
    assert p.reservations == []


def test_safe_protocol_counts_the_ring_with_a_token():
    """j (uid 5, N = 3) starts a pass; ring robot 1 passes it on with the count; back at j from
    behind after 3 messages: 3 robots, so the curve is full and k = 9 is refused."""
    j, i = proto(), proto()
    d = j.step(view(uid=5, ring=(1, 2), inbox=[(MsgType.REQUEST, 9, 9, -1, 0, 0)]), 0.0)
    assert msg(d) == (MsgType.RING, 1, 9, 0, False, False)
    d = j.step(view(uid=5, ring=(1, 2), inbox=[(MsgType.REQUEST, 8, 8, -1, 0, 0)]), 0.05)
    assert d.message.type == MsgType.NONE and j.queued == [8]  # answered from the same count
    d = i.step(view(uid=1, ring=(2, 5), inbox=[(MsgType.RING, 5, 9, 0, 0, 0)]), 0.05)
    assert msg(d) == (MsgType.RING, 2, 9, 1, False, False)
    d = i.step(view(uid=1, ring=(2, 5), inbox=[(MsgType.RING, 5, 7, 0, 0, 0)]), 0.1)
    assert d.message.type == MsgType.NONE  # locked for 9: another pass is dropped
    d = j.step(view(uid=5, ring=(1, 2), inbox=[(MsgType.RING, 2, 9, 2, 0, 0)]), 0.15)
    assert msg(d) == (MsgType.REPLY, 9, 9, 5, True, False)
    assert j.lock_k == -1  # a refusal unlocks j
    d = j.step(view(uid=5, ring=(1, 2)), 0.2)
    assert msg(d) == (MsgType.REPLY, 9, 9, 5, True, False)  # the refusal's copy
    d = j.step(view(uid=5, ring=(1, 2)), 0.25)
    assert msg(d) == (MsgType.REPLY, 8, 8, 5, False, True)  # queued after the count began: busy


def test_safe_protocol_grants_queued_requesters_from_one_loop_count():
    """A loop count of 3 with N = 5 grants k = 9 and the queued 8; with N = 4 only k = 9, and
    the queued 8 is told busy."""
    for n_cap, answers in ((5, [(8, True, True)]), (4, [(8, False, True)])):
        j = proto()
        j.capacities = (n_cap, n_cap)
        j.step(view(uid=5, ring=(1, 2), inbox=[(MsgType.REQUEST, 9, 9, -1, 0, 0)]), 0.0)
        j.step(view(uid=5, ring=(1, 2), inbox=[(MsgType.REQUEST, 8, 8, -1, 0, 0)]), 0.05)
        d = j.step(view(uid=5, ring=(1, 2), inbox=[(MsgType.RING, 2, 9, 2, 0, 0)]), 0.15)
        assert msg(d) == (MsgType.REPLY, 9, 9, 5, True, True)
        for uid, b0, b1 in answers:
            d = j.step(view(uid=5, ring=(1, 2)), 0.2)
            assert msg(d) == (MsgType.REPLY, uid, uid, 5, b0, b1)
        assert j.lock_k == 9 and j.queued == []


def test_safe_protocol_grants_only_what_arrives_within_the_lock():
    """N = 5, T = 7 h = 0.35 s: a loop of 2 (j = 0 and 3) that comes back at 0.25 s leaves room
    for 3 more but time for 2 grants (each arrives within h, one leaves per step): k = 9 and the
    first queued (8) are granted, the second queued (7) is told busy."""
    j = proto()
    j.capacities = (5, 5)
    j.step(view(uid=0, ring=(3, 3), inbox=[(MsgType.REQUEST, 9, 9, -1, 0, 0)]), 0.0)
    j.step(view(uid=0, ring=(3, 3), inbox=[(MsgType.REQUEST, 8, 8, -1, 0, 0),
                                           (MsgType.REQUEST, 7, 7, -1, 0, 0)]), 0.05)
    d = j.step(view(uid=0, ring=(3, 3), inbox=[(MsgType.RING, 3, 9, 1, 0, 0)]), 0.25)
    assert msg(d) == (MsgType.REPLY, 9, 9, 0, True, True)
    assert msg(j.step(view(uid=0, ring=(3, 3)), 0.3)) == (MsgType.REPLY, 8, 8, 0, True, True)
    assert msg(j.step(view(uid=0, ring=(3, 3)), 0.35)) == (MsgType.REPLY, 7, 7, 0, False, True)


def test_safe_newcomer_takes_part_in_no_pass_for_a_lock_time():
    """A robot that has just been admitted drops a token and answers a request busy for a lock
    time, (N + 2) h, so no pass counts the ring before every grant of the pass that admitted it
    has arrived."""
    p = RobotProtocol(EPUCK, 2, claim_tolerance=0.05, control_dt=0.05, capacities=(3, 3),
                      comm_radius=0.5)
    p.step(view(uid=1, admitted=False, distance=0.15), 0.0)
    d = p.step(view(uid=1, ring=(2, 5), inbox=[(MsgType.RING, 5, 9, 0, 0, 0)]), 0.05)
    assert d.message.type == MsgType.NONE
    lock = (3 + 2) * H
    d = p.step(view(uid=1, ring=(2, 5), inbox=[(MsgType.REQUEST, 8, 8, -1, 0, 0)]),
               0.05 + lock - 0.01)
    assert msg(d) == (MsgType.REPLY, 8, 8, 1, False, True)
    d = p.step(view(uid=1, ring=(2, 5), inbox=[(MsgType.RING, 5, 7, 0, 0, 0)]), 0.05 + lock + 0.01)
    assert msg(d) == (MsgType.RING, 2, 7, 1, False, False)


def test_safe_protocol_counts_only_a_loop():
    """A ring robot whose robot ahead is out of reach (0.8 m along the curve, not in sight)
    drops the token without locking (the pass cannot close, so it grants nothing): no loop, so
    no count, and j answers busy when its lock time (N + 2) h is over; a token from the robot
    ahead (not a loop's) is dropped too. A loop that did not come back is no proof of a gap
    (passes collide), so j starts a loop for the next request; a robot that passed a leg's token
    (whose origin has a gap out of reach) answers busy at once for CHAIN_MEMORY instead, with
    no pass and no lock."""
    j, i = proto(), proto()
    wide = (0.8, 0.3)
    d = i.step(view(uid=1, ring=(2, 5), gaps=wide, inbox=[(MsgType.RING, 5, 9, 0, 0, 0)]), 0.0)
    assert d.message.type == MsgType.NONE and i.lock_k == -1 and not i._locked(None, 0.0)
    d = proto().step(view(uid=1, ring=(2, 5), inbox=[(MsgType.RING, 2, 9, 0, 0, 0)]), 0.0)
    assert d.message.type == MsgType.NONE
    j.step(view(uid=5, ring=(1, 3), inbox=[(MsgType.REQUEST, 9, 9, -1, 0, 0)]), 0.0)
    d = j.step(view(uid=5, ring=(1, 3)), (3 + 2) * H - 0.01)
    assert d.message.type == MsgType.NONE
    d = j.step(view(uid=5, ring=(1, 3)), (3 + 2) * H + 0.01)
    assert msg(d) == (MsgType.REPLY, 9, 9, 5, False, True)
    t = (3 + 2) * H + 0.05
    d = j.step(view(uid=5, ring=(1, 3), inbox=[(MsgType.REQUEST, 8, 8, -1, 0, 0)]), t)
    assert msg(d) == (MsgType.RING, 1, 8, 0, False, False)
    r = proto()  # passes a leg's token on: its ring is not a loop
    d = r.step(view(uid=2, ring=(3, 1), inbox=[(MsgType.RING, 1, 9, 4, 0, 1)]), 0.0)
    assert msg(d) == (MsgType.RING, 3, 9, 4, False, True)
    t = (2 * 3 - 1) * H + 0.01  # the leg's lock is over
    d = r.step(view(uid=2, ring=(3, 1), inbox=[(MsgType.REQUEST, 8, 8, -1, 0, 0)]), t)
    assert msg(d) == (MsgType.REPLY, 8, 8, 2, False, True) and not r._locked(None, t)
    t = CHAIN_MEMORY + 0.01
    d = r.step(view(uid=2, ring=(3, 1), inbox=[(MsgType.REQUEST, 8, 8, -1, 0, 0)]), t)
    assert msg(d) == (MsgType.RING, 3, 8, 0, False, False)  # the memory is over: a loop again


def test_safe_protocol_grants_below_n_and_answers_busy_when_the_token_is_lost():
    j = proto()
    j.capacities = (4, 4)
    j.step(view(uid=5, ring=(1, 2), inbox=[(MsgType.REQUEST, 9, 9, -1, 0, 0)]), 0.0)
    d = j.step(view(uid=5, ring=(1, 2), inbox=[(MsgType.RING, 2, 9, 2, 0, 0)]), 0.15)
    assert msg(d) == (MsgType.REPLY, 9, 9, 5, True, True)
    assert j.lock_k == 9  # a grant keeps j locked
    q = proto()
    q.step(view(uid=5, ring=(1, 2), inbox=[(MsgType.REQUEST, 9, 9, -1, 0, 0)]), 0.0)
    d = q.step(view(uid=5, ring=(1, 2)), (3 + 2) * H + 0.01)
    assert msg(d) == (MsgType.REPLY, 9, 9, 5, False, True)


def test_safe_protocol_counts_a_chain_in_one_leg():
    """A chain 1 - 2 - 5 (N = 5) whose only gap out of reach is between j = 5 and the robot
    ahead of it, 1: j sends the leg behind looking for 1; 2 passes it on; 1 is the robot looked
    for and sends it back found; 2 adds itself; j counts n = 3 exactly and grants."""
    j, i, x = proto(), proto(), proto()
    for p in (j, i, x):
        p.capacities = (5, 5)
    wide = 0.8
    d = j.step(view(uid=5, ring=(1, 2), gaps=(wide, 0.25),
                    inbox=[(MsgType.REQUEST, 9, 9, -1, 0, 0)]), 0.0)
    assert msg(d) == (MsgType.RING, 2, 9, 1, False, True)
    d = i.step(view(uid=2, ring=(5, 1), inbox=[(MsgType.RING, 5, 9, 1, 0, 1)]), 0.05)
    assert msg(d) == (MsgType.RING, 1, 9, 1, False, True)
    d = x.step(view(uid=1, ring=(2, 5), gaps=(0.25, wide), inbox=[(MsgType.RING, 2, 9, 1, 0, 1)]),
               0.1)
    assert msg(d) == (MsgType.RING, 2, 9, 1, True, True)
    d = i.step(view(uid=2, ring=(5, 1), inbox=[(MsgType.RING, 1, 9, 1, 1, 1)]), 0.15)
    assert msg(d) == (MsgType.RING, 5, 9, 2, True, True)
    d = j.step(view(uid=5, ring=(1, 2), gaps=(wide, 0.25), inbox=[(MsgType.RING, 2, 9, 2, 1, 1)]),
               0.2)
    assert msg(d) == (MsgType.REPLY, 9, 9, 5, True, True)


def test_safe_protocol_a_leg_that_ends_elsewhere_is_a_lower_bound():
    """A leg whose end is not the robot looked for (two gaps out of reach) counts at least
    c + 1: it refuses when that reaches N (3), else answers busy (N = 5); its end robot sends
    it back not found."""
    end = proto()
    d = end.step(view(uid=4, ring=(2, 7), gaps=(0.25, 0.8), inbox=[(MsgType.RING, 2, 9, 1, 0, 1)]),
                 0.0)
    assert msg(d) == (MsgType.RING, 2, 9, 1, True, False)
    for n_cap, answer in ((3, (True, False)), (5, (False, True))):
        j = proto()
        j.capacities = (n_cap, n_cap)
        j.step(view(uid=5, ring=(1, 2), gaps=(0.8, 0.25),
                    inbox=[(MsgType.REQUEST, 9, 9, -1, 0, 0)]), 0.0)
        d = j.step(view(uid=5, ring=(1, 2), gaps=(0.8, 0.25),
                        inbox=[(MsgType.RING, 2, 9, 2, 1, 0)]), 0.2)
        assert msg(d) == (MsgType.REPLY, 9, 9, 5, *answer)


def test_safe_leg_locks_for_its_own_time():
    """N = 5: a robot that passed a leg's token is locked for T1 = (2 N - 1) h = 9 h, longer
    than a loop's T = 7 h; j waits T1 for its leg to come back, then answers busy."""
    i = proto()
    i.capacities = (5, 5)
    hop = H
    i.step(view(uid=2, ring=(5, 1), inbox=[(MsgType.RING, 5, 9, 1, 0, 1)]), 0.0)
    d = i.step(view(uid=2, ring=(5, 1), inbox=[(MsgType.RING, 1, 8, 3, 0, 0)]), 8 * hop)
    assert d.message.type == MsgType.NONE and i.lock_k == 9
    d = i.step(view(uid=2, ring=(5, 1), inbox=[(MsgType.RING, 1, 8, 3, 0, 0)]), 9 * hop + 0.01)
    assert msg(d) == (MsgType.RING, 5, 8, 4, False, False)
    j = proto()
    j.capacities = (5, 5)
    j.step(view(uid=5, ring=(1, 2), gaps=(0.8, 0.25), inbox=[(MsgType.REQUEST, 9, 9, -1, 0, 0)]),
           0.0)
    assert j.step(view(uid=5, ring=(1, 2), gaps=(0.8, 0.25)), 9 * hop - 0.01).message.type == \
        MsgType.NONE
    d = j.step(view(uid=5, ring=(1, 2), gaps=(0.8, 0.25)), 9 * hop + 0.01)
    assert msg(d) == (MsgType.REPLY, 9, 9, 5, False, True)


def test_requester_backs_off_after_busy():
    p = proto()
    nb = [(4, 0.3, 0.1, 0, 1)]
    p.step(view(uid=7, admitted=False, distance=0.15, nb=nb), 0.0)
    p.step(view(uid=7, admitted=False, distance=0.15, nb=nb,
                inbox=[(MsgType.REPLY, 4, 7, 4, 0, 1)]), 0.1)
    assert not p.refused and p.off_curve == {}
    later = 0.1 + (3 + 3) * H * BACKOFF_FACTORS[backoff_slot(7, 2)]
    d = p.step(view(uid=7, admitted=False, distance=0.15, nb=nb), later - 0.01)
    assert d.message.type == MsgType.NONE
    d = p.step(view(uid=7, admitted=False, distance=0.15, nb=nb), later + 0.01)
    assert msg(d)[:2] == (MsgType.REQUEST, 4)


def test_safe_requester_asks_only_a_ring_robot_beside_its_entry_point():
    """protocol 'safe': the requester asks the nearest ring robot within ENTRY_OFFSET of the
    curve near its own closest point (the tangent line bent by the curvature there, within
    request_range along it), so it
    enters the curve next to the robot that counts it; a nearer robot across a waist is not
    asked. With nobody to ask it slides along the standoff against the ring (SLIDE)."""
    across = (4, 0.0, 0.3, 0, 1)  # 0.3 m away, across the curve's tangent line
    beside = (6, 0.3, 0.12, 0, 1)  # 0.32 m away, on the curve beside the entry point
    p = proto()
    d = p.step(view(uid=7, admitted=False, distance=0.1, nb=[across, beside]), 1.0)
    assert msg(d)[:2] == (MsgType.REQUEST, 6)
    p = proto()
    d = p.step(view(uid=7, admitted=False, distance=0.1, nb=[across]), 1.0)
    assert d.message.type == MsgType.NONE and d.mode == SLIDE
    bent = (6, 0.25, 0.17, 0, 1)  # 0.17 m off the tangent line, 0.25 m along it
    on = {"distance": 0.0, "curve_point": (0.0, 0.0)}
    p = proto()
    d = p.step(view(uid=7, admitted=False, nb=[bent], **on), 1.0)
    assert d.message.type == MsgType.NONE  # a straight curve: not beside the entry point
    p = proto()
    d = p.step(view(uid=7, admitted=False, nb=[bent], curvature=1 / 0.3, **on), 1.0)
    assert msg(d)[:2] == (MsgType.REQUEST, 6)  # a 0.3 m circle bends 0.25^2 / 0.6 = 0.1 m there
    p = proto(get("epuck", protocol="short"))  # the paper's requester: the nearest, and HOLD
    d = p.step(view(uid=7, admitted=False, distance=0.1, nb=[across, beside]), 1.0)
    assert msg(d)[:2] == (MsgType.REQUEST, 4)


def test_slide_moves_against_the_ring_at_the_standoff():
    """SLIDE: the standoff attraction plus b slide_speed against the tangent, so at the
    standoff the velocity command is -slide_speed along the tangent."""
    env = CurveTrackingEnv(curves="circle", n_robots=1, protocol="safe")
    policy = ReferencePolicy(env, fast=False)
    L = policy.layout
    obs = np.zeros((2, L.size))
    obs[:, L["curve_distance"]] = 0.15  # at the standoff, outside
    obs[:, L["curve_point"]] = [0.0, 0.15]  # the curve 0.15 m to the left
    obs[:, L["curve_tangent"]] = [1.0, 0.0]
    obs[:, L["status"]] = [0.0, 0.0, 0.0, -1.0]
    cmd = policy.motion(obs, np.array([HOLD, SLIDE]), np.zeros(2, dtype=np.int64))
    assert abs(cmd[0, 0]) < 1e-9  # held still
    v = cmd[1, 0] * policy.robot.max_speed
    assert v == pytest.approx(-policy.preset.slide_speed)


def test_preset_protocol_must_match_the_env():
    env = CurveTrackingEnv(curves="circle", n_robots=2)  # the default: protocol "safe"
    assert env.cfg.protocol == "safe"
    assert ReferencePolicy(env).preset.protocol == "safe"
    assert ReferencePolicy(env, "paper").preset.protocol == "safe"
    with pytest.raises(ValueError, match="protocol"):
        ReferencePolicy(env, get("epuck", protocol="paper"))
    paper_env = CurveTrackingEnv(curves="circle", n_robots=2, protocol="paper")
    assert ReferencePolicy(paper_env, SHORT).preset.protocol == "short"
    assert ReferencePolicy(paper_env).preset.protocol == "short"  # EPUCK's paper_variant
    assert ReferencePolicy(paper_env, "paper").preset.protocol == "paper"
    with pytest.raises(ValueError, match="protocol"):
        ReferencePolicy(paper_env, get("epuck", protocol="safe"))


# ---------------------------------------------------------------------- policy
def episode(preset="epuck", steps=80, **cfg):
    env = CurveTrackingEnv(**{"curves": "circle", "n_robots": 4, "max_cycles": steps, **cfg})
    policy = ReferencePolicy(env, preset)
    obs, _ = env.reset(seed=3)
    policy.reset()
    actions = []
    while env.agents:
        act = policy(obs)
        actions.append(np.stack([act[a] for a in sorted(act)]))
        obs, *_ = env.step(act)
    return env, actions


def test_policy_is_deterministic_and_in_bounds():
    _, a = episode()
    _, b = episode()
    assert len(a) == len(b) == 80
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
        assert x.dtype == np.float32 and np.all(np.abs(x) <= 1.0) and np.all(np.isfinite(x))


def test_batched_act_matches_the_dict_call():
    env = CurveTrackingEnv(curves="circle", n_robots=4, max_cycles=20)
    p1, p2 = ReferencePolicy(env), ReferencePolicy(env)
    obs, _ = env.reset(seed=1)
    for _ in range(10):
        names = sorted(obs)
        arr = np.stack([obs[a] for a in names])
        uids = np.array([env.possible_agents.index(a) for a in names])
        batched = p2.act(arr, uids)
        act = p1(obs)
        np.testing.assert_array_equal(np.stack([act[a] for a in names]), batched)
        obs, *_ = env.step(act)


def test_batched_encoding_matches_the_codec():
    from baselines.admission import Decision
    from curve_env.spaces import Message

    env = CurveTrackingEnv(curves=["circle", "peanut"], n_robots=5)
    policy = ReferencePolicy(env)
    decisions = [Decision(-1, Message(), STOP), Decision(1, Message(MsgType.CLAIM), APPROACH),
                 Decision(0, Message(MsgType.RING, to=4, uid_k=2, uid_j=3, b0=True), TRACK),
                 Decision(0, Message(MsgType.REPLY, to=0, uid_k=0, uid_j=3, b0=True, b1=True), TRACK)]
    motion = np.array([[0.1, -0.2], [1.5, 0.0], [-1.0, 1.0], [0.0, 0.3]])
    ref = np.stack([env.codec.encode(m, d.target, d.message) for m, d in zip(motion, decisions)])
    np.testing.assert_array_equal(policy._encode(motion, decisions), ref)


def test_holonomic_robot_frame_is_the_world_frame():
    env, _ = episode(preset="paper", steps=10, actuation="holonomic")
    assert np.all(env.record.heading == 0.0)
    env2 = CurveTrackingEnv(curves="circle", n_robots=3, actuation="holonomic", max_cycles=5)
    obs, _ = env2.reset(seed=0)
    policy = ReferencePolicy(env2, "paper")
    obs, *_ = env2.step(policy(obs))
    vel = np.stack([obs[a][env2.layout["velocity"]] for a in env2.agents])
    np.testing.assert_allclose(vel, env2.record.velocity, atol=1e-6)


@pytest.mark.parametrize("fast", [True, False])
def test_policy_skips_leavers_and_handles_joiners(fast):
    env = CurveTrackingEnv(curves="circle", n_robots=3, max_cycles=60,
                           schedule=[{"t": 1.0, "add": 1}, {"t": 2.0, "remove": 1}])
    policy = ReferencePolicy(env, fast=fast)
    obs, _ = env.reset(seed=2)
    while env.agents:
        act = policy(obs)
        assert set(act) == set(env.agents)
        obs, *_ = env.step(act)
    assert len(policy.protocol_uids()) == 3  # the joiner's, not the leaver's


def test_safe_protocol_counts_a_ring_of_two_out_of_reach_by_the_lower_uid():
    """Ring of two (the same robot ahead and behind), 0.9 m apart both ways, nobody in sight:
    the robot of the lower uid counts n = 2 and grants (N = 3); the other answers busy."""
    wide = (0.9, 0.9)
    low, high = proto(), proto()
    d = low.step(view(uid=2, ring=(6, 6), gaps=wide, inbox=[(MsgType.REQUEST, 9, 9, -1, 0, 0)]),
                 0.0)
    assert msg(d) == (MsgType.REPLY, 9, 9, 2, True, True)
    d = high.step(view(uid=6, ring=(2, 2), gaps=wide, inbox=[(MsgType.REQUEST, 8, 8, -1, 0, 0)]),
                  0.0)
    assert msg(d) == (MsgType.REPLY, 8, 8, 6, False, True)
    d = high.step(view(uid=6, ring=(2, 2), inbox=[(MsgType.REQUEST, 7, 7, -1, 0, 0)]), 1.0)
    assert msg(d) == (MsgType.REPLY, 7, 7, 6, False, True)  # busy even with robot 2 in reach
    # a ring of three out of reach (robots ahead and behind differ): nobody can count it
    other = proto()
    d = other.step(view(uid=2, ring=(6, 7), gaps=wide,
                        inbox=[(MsgType.REQUEST, 9, 9, -1, 0, 0)]), 0.0)
    assert msg(d) == (MsgType.REPLY, 9, 9, 2, False, True)


def test_requester_that_gave_every_curve_up_asks_again_and_waits_n_plus_5_hops():
    """Five busy answers from curve 0 give it up (curve 1 next); a refusal by curve 1 leaves
    only the given-up curve 0, which it targets again instead of waiting retry_after. A request
    not answered within (N + 5) h (N = 3) is given up, long before reply_timeout."""
    p = proto()
    nb = [(4, 0.3, 0.1, 0, 1)]
    t = 0.0
    for _ in range(BUSY_GIVE_UP):
        p.waiting_since, p.waiting_for, p.waiting_curve = t, 4, 0
        p.step(view(uid=7, admitted=False, distance=0.15, nb=nb,
                    inbox=[(MsgType.REPLY, 4, 7, 4, 0, 1)]), t)
        t += 0.1
    assert p.gave_up == {0} and 0 in p.refused and p.target_curve() == 1
    p.waiting_since, p.waiting_for, p.waiting_curve = t, 4, 1
    p.step(view(uid=7, admitted=False, distance=0.15, nb=nb, obs_target=1,
                inbox=[(MsgType.REPLY, 4, 7, 4, 1, 0)]), t)
    assert p.gave_up == {0} and p.target_curve() == 0 and p.retry_at is None
    q = proto()
    q.waiting_since, q.waiting_for, q.waiting_curve = 0.0, 4, 0
    wait = (3 + 5) * H
    q.step(view(uid=7, admitted=False, distance=0.15), wait - 0.01)
    assert q.waiting_since == 0.0
    q.step(view(uid=7, admitted=False, distance=0.15), wait + 0.01)
    assert q.waiting_since is None and wait + 0.01 < EPUCK.reply_timeout


def test_hop_timeout_follows_the_env_radio_and_refuses_a_shorter_one():
    """h defaults to the env's radio bound, (message_delay + 1) control steps on a radio without
    loss, so the safe protocol's locks cover a delayed radio; a preset's h below the bound is a
    ValueError naming hop_timeout (the paper's protocols, which have no locks, take any)."""
    assert EPUCK.hop_timeout is None
    for dt, delay in ((0.05, 0), (0.05, 3), (0.02, 5)):
        env = CurveTrackingEnv(curves=["circle"], n_robots=2, control_dt=dt, message_delay=delay)
        assert ReferencePolicy(env).preset.hop_timeout == pytest.approx((delay + 1) * dt)
        longer = ReferencePolicy(env, get("epuck", hop_timeout=0.5)).preset.hop_timeout
        assert longer == 0.5
    env = CurveTrackingEnv(curves=["circle"], n_robots=2, message_delay=3)
    with pytest.raises(ValueError, match="hop_timeout"):
        ReferencePolicy(env, get("epuck", hop_timeout=0.05))
    paper = CurveTrackingEnv(curves=["circle"], n_robots=2, message_delay=3, protocol="paper")
    assert ReferencePolicy(paper, get("epuck", hop_timeout=0.05)).preset.hop_timeout == 0.05
    for bad in (0.0, -1.0, float("nan"), "0.1"):
        with pytest.raises(ValueError, match="hop_timeout"):
            get("epuck", hop_timeout=bad)


def test_repeats_follow_the_env_loss_and_h_covers_the_copies():
    """`Preset.repeats` None: 1 copy on a radio without loss (h as before), more with loss (the
    fewest with loss^r <= 0.05, at most 4), and h grows by the copies' steps, (message_delay +
    repeats) control steps; the paper's protocols send once. A preset h below that bound, or a repeats that is not an integer >= 1, is a
    ValueError naming it."""
    assert EPUCK.repeats is None
    for loss, delay, copies in ((0.0, 0, 1), (0.0, 5, 1), (0.05, 0, 1), (0.1, 0, 2),
                                (0.2, 2, 2), (0.3, 5, 3), (0.6, 1, 4)):
        env = CurveTrackingEnv(curves=["circle"], n_robots=2, message_loss=loss,
                               message_delay=delay)
        p = ReferencePolicy(env).preset
        assert p.repeats == copies and p.hop_timeout == pytest.approx((delay + copies) * 0.05)
        three = ReferencePolicy(env, get("epuck", repeats=3)).preset
        assert three.repeats == 3 and three.hop_timeout == pytest.approx((delay + 3) * 0.05)
    lossy = CurveTrackingEnv(curves=["circle"], n_robots=2, message_loss=0.3, message_delay=2)
    with pytest.raises(ValueError, match="hop_timeout"):
        ReferencePolicy(lossy, get("epuck", hop_timeout=0.15))  # (2 + 1) steps: no room for a copy
    assert ReferencePolicy(lossy, get("epuck", hop_timeout=0.15, repeats=1)).preset.repeats == 1
    paper = CurveTrackingEnv(curves=["circle"], n_robots=2, message_loss=0.3, protocol="paper")
    assert ReferencePolicy(paper).preset.repeats == 1
    for bad in (0, -1, 1.5, True, "2", float("nan")):
        with pytest.raises(ValueError, match="repeats"):
            get("epuck", repeats=bad)
