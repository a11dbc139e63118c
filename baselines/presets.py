"""Named parameter sets of the reference controller: the paper's and one tuned for e-pucks."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

LAWS = ("parametric", "implicit")
DYNAMICS = ("acceleration", "velocity")
OMEGA_UNITS = ("points", "m", "speed")
PROTOCOLS = (None, "safe", "paper", "short")
BUS_RULES = {"safe": "safe", "paper": "paper", "short": "paper"}
"""the env protocol (`curve_env.comms`) each preset protocol needs"""
IMPLICIT_FIELDS = ("f", "signed_distance")


@dataclass(frozen=True)
class Preset:
    """Gains and protocol settings of `baselines.policy.ReferencePolicy` (SI units).

    The control law (paper eqs. 2-10 and 22-26) is the force

        F = attraction(K, omega) + f_r(K_r, d_s) + f_q(K_u, u_d)

    applied either as the paper's acceleration, x'' = F - b x' (`dynamics="acceleration"`), or as
    its overdamped velocity form, x' = F / b (`dynamics="velocity"`, for velocity-commanded robots).
    """

    name: str = "custom"
    """label used in reports"""
    law: str = "parametric"
    """'parametric' (attraction to g(u* + omega), eqs. 22-26) or 'implicit' (-K grad f^2 + f_t, eqs. 2-6)"""
    implicit_field: str = "f"
    """the field f of the implicit law on implicit curves: 'f', the curve's own (eqs. 2-6 as
    printed; the normal stiffness is 2 K |grad f|^2), or 'signed_distance' (2 K everywhere);
    curves of the other kinds have no f of their own and always use the signed distance"""
    dynamics: str = "velocity"
    """'acceleration' (paper eq. 2, x'' = F - b x') or 'velocity' (x' = F / b)"""
    K: float = 90.0
    """attraction gain K [1/s^2]; in the velocity form K / b is the approach rate [1/s]"""
    K_u: float = 45.0
    """along-curve spacing gain K_u of f_q [1/s^2]"""
    K_r: float = 300.0
    """repulsion gain K_r of f_r inside the safety distance [1/s^2]"""
    b: float = 15.0
    """damping b [1/s]"""
    omega: float = 1.0
    """look-ahead: a number of curve points ('points'), an arc length [m] ('m'), or a multiple of
    the observed desired speed ('speed': the steady speed K * ds / b equals omega * desired)"""
    omega_unit: str = "speed"
    """unit of `omega`: 'points', 'm' or 'speed'"""
    d_s: float = 0.11
    """safety distance d_s of the repulsion f_r between robot centres [m]"""
    yield_distance: float = 0.06
    """robots not admitted keep d_s + this from admitted robots, so they give way [m]"""
    lookahead: float = 0.015
    """unicycle only: distance l of the feedback-linearized point P ahead of the axle [m]"""
    turn_feedforward: bool = True
    """unicycle only: add l * kappa * v_along to P's lateral velocity so the axle, not P, follows the curve"""
    standoff: float = 0.15
    """distance from its target curve at which a robot waits for admission [m]"""
    request_range: float = 0.35
    """a waiting robot requests admission from an admitted robot closer than this [m]"""
    protocol: str | None = None
    """None: follow the env's `protocol` ('safe', the default: 'safe', `docs/admission.md`;
    'paper': then `paper_variant`); 'safe': a counting
    ring token with locks (never above N, no false refusal); 'paper': Algorithms 1 and 2 as
    printed; 'short': the paper's answers with fewer messages -- Algorithm 1 grants if either gap
    is free, and a message turned back (m = 1) goes straight to j when j is in sight. 'paper' and
    'short' need the env's protocol='paper', 'safe' its protocol='safe'"""
    paper_variant: str = "short"
    """the protocol a preset that follows the env runs when the env's protocol is 'paper':
    'short' (fewer messages, what the e-puck preset always ran) or 'paper' (the paper preset)"""
    slide_speed: float = 0.04
    """protocol 'safe': the speed at which a requester that has nobody to ask moves along the
    curve at the standoff against the ring's direction (mode SLIDE), so ring robots pass it
    faster and it meets a chain's end robot, the robots that can count a chain [m/s]"""
    chase_speed: float = 0.0
    """gap closing (beyond the paper, `baselines.controller.gap_closing`, an option: README,
    "Admission you can trust", has what it changes): a chain head's top extra speed along the
    curve [m/s], used only by robots that learned within CHASE_WINDOW that their ring has two
    gaps out of reach (protocol 'safe' only: no other protocol's rule can teach it); 0 is the
    paper's law (the paper preset's); the e-puck preset takes 0.04"""
    hop_timeout: float | None = None
    """protocol 'safe': h, the longest one ring hop or reply may take [s]; a loop of a ring of
    N takes N hops, a robot that passed it stays locked (N + 2) h. None: the env's radio bound,
    (message_delay + repeats) control steps (`hop_timeout`: the last copy of a message leaves
    repeats - 1 steps after the first); a value below that bound breaks the safety argument's
    assumption 2 (docs/admission.md), and `ReferencePolicy` refuses it"""
    repeats: int | None = None
    """protocol 'safe': how many times an admitted robot sends each ring message and each reply
    (a refusal at least twice), on consecutive steps, so a hop or an answer is lost only if
    every copy is (the bus drops a copy after a delivered one as malformed: nothing counts
    twice). None: derived from the env's message loss (`repeats`: 1 without loss or up to
    0.05, 2 at 0.1, 3 at 0.3); h covers the copies' extra steps (`hop_timeout`). The paper's
    protocols send once"""
    gap_margin: float = 0.03
    """a gap counts as free only if larger than u_d * (1 + gap_margin)"""
    reply_timeout: float = 4.0
    """a requester gives up waiting for a reply after this long [s]"""
    reserve_timeout: float = 20.0
    """a granted place is counted against the granter's gap at most this long [s]"""
    claim_retry: float = 1.0
    """wait between claims of an empty curve [s]"""
    clear_distance: float = 0.2
    """robots refused by every curve wait at least this far from all curves [m]"""
    retry_after: float = 20.0
    """robots refused by every curve retry admission after this long [s]"""

    def __post_init__(self) -> None:
        if self.law not in LAWS:
            raise ValueError(f"law must be one of {LAWS}, got {self.law!r}")
        if self.implicit_field not in IMPLICIT_FIELDS:
            raise ValueError(f"implicit_field must be one of {IMPLICIT_FIELDS}, "
                             f"got {self.implicit_field!r}")
        if self.dynamics not in DYNAMICS:
            raise ValueError(f"dynamics must be one of {DYNAMICS}, got {self.dynamics!r}")
        if self.omega_unit not in OMEGA_UNITS:
            raise ValueError(f"omega_unit must be one of {OMEGA_UNITS}, got {self.omega_unit!r}")
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}, got {self.protocol!r}")
        if self.paper_variant not in ("paper", "short"):
            raise ValueError(f"paper_variant must be 'paper' or 'short', got {self.paper_variant!r}")
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("name", "law", "implicit_field", "dynamics", "omega_unit", "paper_variant",
                          "turn_feedforward", "protocol") or (
                              f.name in ("hop_timeout", "repeats") and v is None):
                continue
            if f.name == "repeats":
                if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                    raise ValueError(f"Preset.repeats must be an integer >= 1 or None, got {v!r}")
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"Preset.{f.name} must be a finite number, got {v!r}")
            if v < 0 or (v == 0 and f.name not in ("gap_margin", "K_u", "K_r", "yield_distance",
                                                   "slide_speed", "chase_speed")):
                raise ValueError(f"Preset.{f.name} must be > 0, got {v!r}")


PAPER = Preset(
    name="paper", law="parametric", dynamics="acceleration", K=100.0, K_u=500.0, K_r=500.0,
    b=15.0, omega=5.0, omega_unit="points", d_s=0.1, paper_variant="paper",
)
"""The paper's parameters (Section V): K=100, K_u=K_r=500, b=15, omega=5 points (curves of 400
points, env `curve_resolution=400`), for holonomic point masses (env `actuation="holonomic"`).
Its admission protocol is the env's: env `protocol="paper"` (which `paper_env_config` sets) gives
Algorithms 1 and 2 as printed.
The steady speed is K * 5 * h / b for point spacing h (0.26 m/s on the 400-point circle). The
paper integrates its law in continuous time; sampled, these gains need a short control period
(env `control_dt`, `substeps`): on the env's integrator the ring's alternating mode (stiffness
4 K_u) is unstable above 12 ms at 4 substeps (spectral radius 1.07 at 50 Hz with 8 substeps,
1.70 at 20 Hz with 16), and a compressed ring with robots inside d_s (4 (K_u + K_r)) above 6 ms. `paper_env_config` runs it
at 5 ms with 4 substeps, where every mode has radius <= 0.994 (docs/stability.md,
`python -m benchmarks.stability`). With the implicit law and the curve's own f the normal
stiffness is 2 K |grad f|^2, which depends on how f is scaled (the benchmark prints it)."""

EPUCK = Preset(
    name="epuck", law="parametric", dynamics="velocity", K=90.0, K_u=90.0, K_r=300.0, b=15.0,
    omega=1.0, omega_unit="speed", d_s=0.11, lookahead=0.015, implicit_field="signed_distance",
    chase_speed=0.04,
)
"""Tuned for velocity-commanded e-pucks (0.129 m/s): approach rate K / b = 6 /s, so the
look-ahead is ds = desired * b / K (13 mm at 0.08 m/s; the chord cuts a 82 mm bend by 1 mm);
spacing rate K_u / b = 6 /s (a full ring of 19 evens out to 0.97 u_d within 30 s); repulsion
rate K_r / b = 20 /s inside d_s = 0.11 m. The implicit law runs on the signed distance: with
the curve's own f the approach rate 2 K |grad f|^2 / b reaches 950 /s on `implicit_loop`
(|grad f| up to 8.9), far beyond the 2 / dt = 40 /s a 20 Hz velocity loop holds (measured:
speed error 80 %, against 0.04 % with the signed distance). Gap closing at 0.04 m/s (a third of
the top speed; `chase_speed`), for a ring the safe protocol proved it cannot count."""

PRESETS = {"paper": PAPER, "epuck": EPUCK}


def radio_bound(control_dt: float, message_delay: int, repeats: int = 1) -> float:
    """The longest a message may take to be read [s]: its delay plus the step it is read in,
    plus, sent `repeats` times on consecutive steps, the steps its last copy leaves later."""
    return (int(message_delay) + int(repeats)) * float(control_dt)


REPEAT_LOSS = 0.05
"""`repeats`: copies until a message is lost, every copy of it, at most this often"""
MAX_REPEATS = 4
"""`repeats`: at most this many copies (each one more makes h a control step longer)"""


def repeats(message_loss: float) -> int:
    """The copies a 'safe' robot sends of each ring message and reply on a radio that loses
    `message_loss` of its messages (`Preset.repeats` None): the fewest r with loss^r at most
    REPEAT_LOSS, at most MAX_REPEATS -- 1 up to a loss of 0.05 (and without loss: nothing
    changes there), 2 at 0.1 and 0.2, 3 at 0.3 (a hop lost 2.7 % of the time, not 30 %)."""
    loss, r = float(message_loss), 1
    while loss ** r > REPEAT_LOSS and r < MAX_REPEATS:
        r += 1
    return r


def hop_timeout(preset: Preset, control_dt: float, message_delay: int,
                message_loss: float = 0.0) -> Preset:
    """`preset` with `repeats` and h resolved for an env of `control_dt` [s], `message_delay`
    [steps] and `message_loss`: repeats None becomes `repeats(message_loss)` under protocol
    'safe' (1 under the others, which send once); h None becomes `radio_bound`; a 'safe' preset
    whose h is below it raises ValueError naming hop_timeout (its locks would end before a hop,
    or a grant's last copy, is read). A preset's protocol None counts as 'safe' here
    (`RobotProtocol` runs 'safe' then)."""
    copying = (preset.protocol or "safe") == "safe"
    if preset.repeats is None:
        preset = replace(preset, repeats=repeats(message_loss) if copying else 1)
    copies = preset.repeats if copying else 1
    bound = radio_bound(control_dt, message_delay, copies)
    if preset.hop_timeout is None:
        return replace(preset, hop_timeout=bound)
    if copying and preset.hop_timeout < bound * (1.0 - 1e-9):
        raise ValueError(f"hop_timeout={preset.hop_timeout!r} s is below the env's radio bound "
                         f"(message_delay + repeats) * control_dt = {bound!r} s (repeats="
                         f"{copies}): protocol 'safe' needs every hop read within hop_timeout "
                         "(None takes the bound)")
    return preset


def get(preset: str | Preset, **overrides) -> Preset:
    """A preset by name ('paper', 'epuck') or as given, with field overrides."""
    if isinstance(preset, Preset):
        p = preset
    elif isinstance(preset, str) and preset in PRESETS:
        p = PRESETS[preset]
    else:
        raise ValueError(f"unknown preset {preset!r}; available: {sorted(PRESETS)} or a Preset")
    return replace(p, **overrides) if overrides else p


def paper_env_config(**config) -> dict:
    """Env config reproducing the paper's setting (Section V) for the PAPER preset.

    Starts from `config` (env keys) and sets: the paper's admission protocol (Algorithms 1 and
    2, env `protocol="paper"`), holonomic point masses, curves of 400 points,
    200 Hz control with 4 substeps (the fastest rate at which every mode of the paper's
    linearised law decays with a margin of 1.2 in dt, docs/stability.md), and the desired speed the
    paper's omega = 5 points implies on the first (preferred) curve, K * 5 * h / b with
    h = L / 400, with a robot config fast enough for it. Keys given in `config` win.
    """
    from curve_env.env import CurveTrackingEnv

    base = {"protocol": "paper", "actuation": "holonomic", "curve_resolution": 400,
            "control_dt": 0.005, "substeps": 4}
    cfg = {**base, **config}
    curve = CurveTrackingEnv(**{k: v for k, v in cfg.items() if k != "desired_speed"}).curves[0]
    speed = PAPER.K * PAPER.omega * (curve.length / len(curve.vertices)) / PAPER.b
    wheel = 0.0205  # e-puck wheel radius [m]: the wheel speed that allows 1.5 x this speed
    robot = {"max_wheel_speed": 1.5 * speed / wheel, "max_accel": 20.0,
             "holonomic_max_speed": max(0.5, 1.5 * speed)}
    return {**base, "desired_speed": speed, "robot": robot, **config}
