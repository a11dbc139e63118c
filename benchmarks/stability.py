"""Spectral radius of the paper preset's linearised law on the env's own integrator.

    python -m benchmarks.stability            # the tables (1 s)
    python -m benchmarks.stability --ring     # and the compressed ring in the env (2 min)

Prints (1) the integrator coefficients measured on `curve_env.physics.World` against the
discrete map below, (2) the spectral radius of every mode of the linearised law for a range of
control periods, (3) the critical period of each mode and (4) the stiffness of the implicit law
on the implicit built-ins when f is the curve's own field. The derivation is in
docs/stability.md.

The map. A holonomic robot gets an acceleration command a, held over the control step dt
(zero-order hold), and pymunk runs `substeps` S substeps of h = dt / S; each one moves the body
with its current velocity, then the pivot joint sets the velocity to the old one plus a h
(`curve_env.physics`: positions are integrated before velocities are solved). Over a control
step, with the clamps inactive:

    x' = x + dt v + c dt^2 a,   v' = v + dt a,   c = (S - 1) / (2 S)

The linearised law of one mode of stiffness k [1/s^2] and damping b [1/s] is a = -k x - b v, so
the state (x, v) goes through A = [[1 - c k dt^2, dt - c b dt^2], [-k dt, 1 - b dt]].
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from baselines.presets import PAPER, Preset

MARGIN = 1.2
"""the chosen control period is at most the smallest critical period divided by this"""
SUBSTEP = 0.00125
"""physics substep h of the chosen rate [s]"""


def hold_factor(substeps: int) -> float:
    """c of x' = x + dt v + c dt^2 a: (S - 1) / (2 S) for S substeps (1/2 is the exact hold)."""
    return (substeps - 1) / (2 * substeps)


def step_matrix(k: float, b: float, dt: float, substeps: int) -> NDArray[np.float64]:
    """(2, 2) transition of (x [m], v [m/s]) over one control step dt [s] under a = -k x - b v."""
    c = hold_factor(substeps)
    return np.array([[1.0 - c * k * dt * dt, dt - c * b * dt * dt], [-k * dt, 1.0 - b * dt]])


def spectral_radius(k: float, b: float, dt: float, substeps: int) -> float:
    return float(np.abs(np.linalg.eigvals(step_matrix(k, b, dt, substeps))).max())


def critical_dt(k: float, b: float, substeps: int) -> float:
    """Smallest dt [s] > 0 at which the spectral radius reaches 1, for k > 0.

    Jury's conditions for A (all three hold <=> both eigenvalues inside the unit circle):
    det A = 1 - b dt + (1 - c) k dt^2 < 1, i.e. dt < b / ((1 - c) k) = 2 S b / ((S + 1) k);
    1 - tr + det = k dt^2 > 0 (always); 1 + tr + det = 4 - 2 b dt + k dt^2 / S > 0, false
    between the roots S (b -+ sqrt(b^2 - 4 k / S)) / k when b^2 >= 4 k / S."""
    c = hold_factor(substeps)
    crit = b / ((1.0 - c) * k)
    disc = b * b - 4.0 * k / substeps
    if disc >= 0.0:
        crit = min(crit, substeps * (b - math.sqrt(disc)) / k)
    return crit


def modes(p: Preset = PAPER) -> dict[str, float]:
    """Stiffness k [1/s^2] of each mode of the linearised law (f in its linear range).

    attraction: K normal to the curve (parametric, eqs. 23-26; the implicit law with the signed
    distance has 2 K, with the curve's f 2 K |grad f|^2, see `implicit_stiffness`); along the
    curve without neighbours: 0 (the attraction point moves with the robot). Ring (f_q, eq. 10,
    compressed: both gaps below u_d): the discrete Laplacian K_u (u_{i+1} - 2 u_i + u_{i-1}),
    eigenvalues 2 K_u (1 - cos theta), the alternating mode 4 K_u. Repulsion (f_r, eqs. 8-9,
    inside d_s): a pair's relative motion 2 K_r, a chain's alternating mode 4 K_r; robots inside
    d_s on a compressed ring add both."""
    return {
        "attraction K": p.K,
        "ring alternating 4 K_u": 4.0 * p.K_u,
        "repulsion pair 2 K_r": 2.0 * p.K_r,
        "repulsion chain 4 K_r": 4.0 * p.K_r,
        "ring + chain 4 (K_u + K_r)": 4.0 * (p.K_u + p.K_r),
    }


def measured_coefficients(dt: float, substeps: int) -> tuple[float, float, float]:
    """(dx/dv, dx/da, dv/da) of one control step of `curve_env.physics.World` (holonomic, clamps
    inactive): should be (dt, c dt^2, dt)."""
    from curve_env.physics import World
    from curve_env.robot import RobotParams

    robot = RobotParams(max_accel=100.0, holonomic_max_speed=10.0)
    world = World(robot, n_slots=1, arena=(2.0, 1.5), control_dt=dt, substeps=substeps,
                  actuation="holonomic")
    world.add(np.array([0]), np.array([[1.0, 0.75]]), np.array([0.0]))
    a = 1.0
    world.step(np.array([[a, 0.0]]))
    st = world.state()
    x1, v1 = st.position[0, 0] - 1.0, st.velocity[0, 0]
    world.step(np.zeros((1, 2)))
    x2 = world.state().position[0, 0] - 1.0
    world.close()
    return (x2 - x1) / v1, x1 / a, v1 / a


def implicit_stiffness(names: tuple[str, ...] = ("peanut", "implicit_loop")) -> dict[str, tuple]:
    """For each implicit built-in: (min, max) of |grad f| over its vertices (f signed > 0
    outside, the env's `ImplicitField`) and the normal stiffness 2 K |grad f|^2 there."""
    from curve_env.curves import make
    from curve_env.tasks import ImplicitField

    out = {}
    for name in names:
        field = ImplicitField.of(make(name))
        _, g = field.evaluate(field.curve.vertices)
        norm = np.hypot(g[:, 0], g[:, 1])
        out[name] = (float(norm.min()), float(norm.max()))
    return out


def chosen_rate(p: Preset = PAPER) -> tuple[float, int]:
    """(control_dt [s], substeps): substeps of `SUBSTEP`, the largest such dt at most the
    smallest critical period of `modes` divided by `MARGIN`."""
    best = (SUBSTEP, 1)
    for s in range(1, 65):
        dt = s * SUBSTEP
        # relative 1e-12: dt = 5 ms against a critical 6 ms is a margin of 1.2 up to rounding
        if all(dt * MARGIN <= critical_dt(k, p.b, s) * (1 + 1e-12) for k in modes(p).values()):
            best = (dt, s)
    return best


def compressed_ring(control_dt: float, substeps: int, seconds: float = 40.0,
                    squeeze: float = 1.3) -> tuple[float, float]:
    """The ring mode in the env: 13 robots at capacity on the 400-point circle, paper preset; from
    15 s on (all admitted) the policy is told u_d is `squeeze` times the env's, so f_q acts on
    both gaps of every robot (the linear, compressed regime). Returns the mean over t > 25 s of
    the standard deviation of the ring gaps [m] and the fraction of steps with an acceleration
    command at the clamp."""
    from baselines import ReferencePolicy
    from baselines.presets import paper_env_config
    from curve_env.env import CurveTrackingEnv

    cfg = paper_env_config(curves="circle", control_dt=control_dt, substeps=substeps)
    env = CurveTrackingEnv(max_cycles=round(seconds / control_dt), n_robots=13, **cfg)
    policy = ReferencePolicy(env, "paper")
    spacing = env.layout["spacing"]
    obs, _ = env.reset(seed=11)
    policy.reset()
    spread, clamped = [], []
    while env.agents:
        rec = env.record
        if rec.time > 15.0 and (rec.assigned >= 0).all():
            obs = {a: o.copy() for a, o in obs.items()}
            for o in obs.values():
                o[spacing] *= squeeze
        actions = policy(obs)
        obs, *_ = env.step(actions)
        rec = env.record
        if rec.time > 25.0:
            spread.append(float(rec.ring_gap[:, 0].std()))
            clamped.append(max(float(np.hypot(*a[:2])) for a in actions.values()) >= 0.999)
    env.close()
    return float(np.mean(spread)), float(np.mean(clamped))


def main(ring: bool = False) -> None:
    p = PAPER
    print(f"PAPER preset: K={p.K}, K_u={p.K_u}, K_r={p.K_r}, b={p.b}\n")
    print("integrator, one control step of physics.World (measured | the map):")
    for dt, s in ((0.05, 16), (0.02, 8), (0.005, 4)):
        m = measured_coefficients(dt, s)
        c = hold_factor(s)
        print(f"  dt={1e3 * dt:5.2f} ms S={s:2d}: dx/dv={m[0]:.6g} | {dt:.6g}, "
              f"dx/da={m[1]:.6g} | {c * dt * dt:.6g} (c={c:.4f}), dv/da={m[2]:.6g} | {dt:.6g}")
    md = modes(p)
    rates = ((0.05, 16), (0.02, 8), (0.0125, 5), (0.01, 4), (0.008, 4), (0.00625, 5), (0.005, 4),
             (0.005, 2))
    print("\nspectral radius per control step (> 1: the mode grows):")
    print("  " + f"{'dt [ms]':>8} {'S':>3} " + " ".join(f"{name:>27}" for name in md))
    for dt, s in rates:
        row = " ".join(f"{spectral_radius(k, p.b, dt, s):27.4f}" for k in md.values())
        print(f"  {1e3 * dt:8.2f} {s:3d} {row}")
    print("\ncritical control period [ms] (spectral radius 1) by substeps S:")
    for name, k in md.items():
        crit = ", ".join(f"S={s}: {1e3 * critical_dt(k, p.b, s):.2f}" for s in (1, 2, 4, 8, 16))
        print(f"  {name:>27} (k={k:6g}): {crit}; S -> inf: "
              f"{1e3 * critical_dt(k, p.b, 10**6):.2f}")
    dt, s = chosen_rate(p)
    print(f"\nchosen: control_dt={dt} s ({1 / dt:.0f} Hz), substeps={s} (h={1e3 * dt / s:.2f} ms): "
          + ", ".join(f"{name} {spectral_radius(k, p.b, dt, s):.4f}" for name, k in md.items()))
    print("\nimplicit law with the curve's own f (normal stiffness 2 K |grad f|^2):")
    for name, (lo, hi) in implicit_stiffness().items():
        k_lo, k_hi = 2 * p.K * lo * lo, 2 * p.K * hi * hi
        print(f"  {name}: |grad f| in [{lo:.3f}, {hi:.3f}] (ratio {hi / lo:.2f}), "
              f"k in [{k_lo:.0f}, {k_hi:.0f}] 1/s^2, critical dt at S={s}: "
              f"{1e3 * critical_dt(k_hi, p.b, s):.2f} ms, radius at the chosen rate "
              f"{spectral_radius(k_hi, p.b, dt, s):.4f}")


    if ring:
        print("\ncompressed ring in the env (circle, 13 robots, f_q on both gaps from 15 s):")
        for rate in ((0.02, 8), (0.01, 4), (dt, s)):
            sd, clamp = compressed_ring(*rate)
            print(f"  dt={1e3 * rate[0]:5.2f} ms S={rate[1]}: ring-gap std after 25 s "
                  f"{1e3 * sd:.3f} mm, steps at the acceleration clamp {100 * clamp:.0f} %")


if __name__ == "__main__":
    import sys

    main(ring="--ring" in sys.argv[1:])
