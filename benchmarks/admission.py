"""Admission without the referee: over-grants, false refusals, messages and liveness per protocol.

    python -m benchmarks.admission                  # all tables, 100 episodes per protocol
    python -m benchmarks.admission --episodes 20 --bridged-episodes 10 --radio-episodes 10 \
        --horizon-episodes 0 --fill-episodes 0

Scenario (seeded, referee off): two disjoint circles of capacities N = 5 and 4, 12 robots at
reset, two random leavers at 8 s and 3 simultaneous joiners at 10 s, 2 more leavers at 16 s and
2 joiners at 18 s; 30 s episodes; the radio's range 0.5 m (the env's default: many sparse rings
have gaps it does not bridge) and 0.8 m (every gap bridged). Definitions (`docs/admission.md`):

over-grant
    an admission (reply [1, 1] or claim) after which its curve holds more than N robots;
false refusal
    a refusal ([1, 0]) of curve c while c held fewer than N robots during the whole attempt,
    from the request's arrival to the refusal ("room when the request began", and no other
    robot filled it meanwhile);
messages per admission
    the attempt's request, valid ring messages and reply, over 2 n (n = robots on the curve when
    the request arrived; the paper's bound is 1);
undecided
    robots alive at the end neither admitted nor refused by every curve;
time to admission
    from a robot's first observation to its admission [s];
curve from empty
    the claims' full-curve scenario (N robots from random starts on one built-in curve, the
    referee off): the time until the curve first holds N, and whether it ever held more;
horizon
    the same scenario run longer (60 s, 120 s: the last joiners, at 18 s, have 42 s and 102 s):
    undecided robots then are not a matter of the 30 s episode being short.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field

import numpy as np

from baselines import ReferencePolicy
from baselines.presets import get
from curve_env.env import CurveTrackingEnv

TWO_CURVES = [
    {"type": "builtin", "name": "circle", "params": {"center": [0.5, 0.75], "radius": 0.35},
     "spacing": 0.43},
    {"type": "builtin", "name": "circle", "params": {"center": [1.5, 0.75], "radius": 0.3},
     "spacing": 0.47},
]
"""two disjoint circles with capacities N1 = 5 and N2 = 4"""
SCHEDULE = [{"t": 8, "remove": 2}, {"t": 10, "add": 3}, {"t": 16, "remove": 2},
            {"t": 18, "add": 2}]
"""joins and leaves, joiners arriving together"""
SECONDS = 30.0
"""episode length [s]"""


@dataclass
class Tally:
    """Totals over episodes of one setting."""

    episodes: int = 0
    episodes_over: int = 0
    admissions: int = 0
    over_grants: int = 0
    refusals: int = 0
    false_refusals: int = 0
    undecided: int = 0
    robots: int = 0
    ratios: list = field(default_factory=list)
    waits: list = field(default_factory=list)
    overrides: int = 0
    drift: float = 0.0
    """the largest change of a robot's arc gap ahead [m] over a lock time ((N + 2) h), its robot
    ahead the same at both ends: why a count in two legs cannot be proved exact from gaps"""
    order_changes: int = 0
    """steps at which some admitted robot's robot ahead changed while no robot joined or left
    the curves: assumption 1 (the ring keeps its order) fails at those steps"""
    traces: list = field(default_factory=list)
    """(seed, uid, its attempts) of each undecided robot: (start step, end step, asked robot,
    curve, robots on it, outcome, ring messages) per attempt, oldest first"""


def episode(seed: int, protocol: str, tally: Tally, *, loss: float = 0.0, delay: int = 0,
            referee: bool = False, seconds: float = SECONDS,
            comm_radius: float | None = None, chase_speed: float | None = None) -> None:
    """Run one seeded episode of the scenario and add its figures to `tally` (`comm_radius`
    [m]: the radio's and the sensors' range, the env's default unless given; `chase_speed`
    [m/s]: the reference's gap closing, `Preset.chase_speed`, 0 the paper's law, None the
    e-puck preset's)."""
    radio = {} if comm_radius is None else {"comm_radius": comm_radius,
                                            "sensing_radius": comm_radius}
    env = CurveTrackingEnv(curves=TWO_CURVES, n_robots=12, schedule=SCHEDULE,
                           max_cycles=round(seconds / 0.05), protocol=env_protocol(protocol),
                           referee=referee, message_loss=loss, message_delay=delay, **radio)
    # h: the env's radio bound, delay + repeats steps
    preset = get("epuck", protocol=protocol,
                 **({} if chase_speed is None else {"chase_speed": chase_speed}))
    policy = ReferencePolicy(env, preset)
    obs, _ = env.reset(seed=seed)
    policy.reset()
    caps = env.capacities
    loads = [np.zeros(len(caps), dtype=np.int64)]  # robots per curve after each step
    first_seen: dict[int, int] = {int(s): 0 for s in env.record.slots}
    admitted_at: dict[int, int] = {}
    hop = round(policy.preset.hop_timeout / env.cfg.control_dt)  # h [control steps]
    lock_steps = (int(np.max(caps)) + 2) * hop  # a lock time [control steps]
    lay = env.layout
    gaps: dict[int, list] = {}  # slot -> [(step, uid ahead, gap ahead)] while admitted
    ring_before: dict[int, tuple] = {}  # slot -> (curve, uid ahead) of the admitted robots
    while env.agents:
        obs, *_ = env.step(policy(obs))
        ring: dict[int, tuple] = {}
        for agent, o in obs.items():
            status = o[lay["status"]]
            if status[0] > 0.5:
                slot, ahead = int(round(status[1])), int(round(o[lay["ring_uid"]][0]))
                ring[slot] = (int(round(status[3])), ahead)
                gaps.setdefault(slot, []).append((env._cycle, ahead, float(o[lay["ring_gap"]][0])))
        same_members = {s: c for s, (c, _) in ring.items()} == {
            s: c for s, (c, _) in ring_before.items()}
        tally.order_changes += same_members and ring != ring_before
        ring_before = ring
        rec = env.record
        a = rec.assigned
        loads.append(np.bincount(a[a >= 0], minlength=len(caps)))
        for s, c in zip(rec.slots.tolist(), a.tolist()):
            first_seen.setdefault(s, env._cycle)
            if c >= 0 and s not in admitted_at:
                admitted_at[s] = env._cycle
    loads = np.asarray(loads)
    over_any = False
    for att in env.admission_attempts:
        if att.outcome in ("admitted", "claimed"):
            tally.admissions += 1
            if loads[att.end_step, att.curve] > caps[att.curve]:
                tally.over_grants += 1
                over_any = True
            if att.outcome == "admitted":
                tally.ratios.append(att.messages / (2.0 * max(att.n_on_curve, 1)))
        elif att.outcome == "refused":
            tally.refusals += 1
            window = loads[att.start_step:att.end_step + 1, att.curve]
            if window.max() < caps[att.curve]:
                tally.false_refusals += 1
    over_any |= bool((loads > caps).any())
    tally.episodes += 1
    tally.episodes_over += over_any
    bus = env._bus
    alive = env.record.slots
    undecided = (bus.assigned[alive] < 0) & ~bus.refused[alive].all(axis=1)
    tally.undecided += int(undecided.sum())
    for u in alive[undecided].tolist():
        tally.traces.append((seed, u, [
            (a.start_step, a.end_step, a.uid_j, a.curve, a.n_on_curve, a.outcome, a.rings)
            for a in env.admission_attempts if a.uid_k == u]))
    tally.robots += int(alive.size)
    dt = env.cfg.control_dt
    tally.waits += [(admitted_at[s] - first_seen[s]) * dt for s in admitted_at]
    tally.overrides += env.message_counters.referee_overrides
    for series in gaps.values():
        at = {step: (uid, gap) for step, uid, gap in series}
        for step, uid, gap in series:
            later = at.get(step + lock_steps)
            if later is not None and later[0] == uid >= 0:
                tally.drift = max(tally.drift, abs(later[1] - gap))
    env.close()


def env_protocol(protocol: str) -> str:
    """The env's protocol (the bus rules) for a preset protocol."""
    return "safe" if protocol == "safe" else "paper"


BRIDGED = 0.8
"""a radio and sensing range [m] beyond both circles' diameters (0.7 and 0.6 m): every ring gap
is bridged, so every pass is a loop (`docs/admission.md`, "Liveness")"""


def rates(episodes: int, bridged_episodes: int, seed0: int = 0) -> list[tuple]:
    rows = []
    for protocol, radius in (("safe", None), ("paper", None), ("safe", BRIDGED),
                             ("paper", BRIDGED)):
        t = Tally()
        for seed in range(seed0, seed0 + (episodes if radius is None else bridged_episodes)):
            episode(seed, protocol, t, comm_radius=radius)
        if t.episodes:
            rows.append((protocol, radius, t))
    return rows


RADIO_ROWS = ((0.0, 0), (0.1, 0), (0.3, 0), (0.0, 1), (0.0, 3), (0.0, 5), (0.1, 3), (0.3, 5))
"""the (message_loss, message_delay [steps]) settings of the radio table"""


def radio(episodes: int, comm_radius: float | None = None, seconds: float = SECONDS,
          seed0: int = 1000, rows_of: tuple = RADIO_ROWS,
          chase_speed: float | None = None) -> list[tuple]:
    rows = []
    for loss, delay in rows_of:
        t = Tally()
        for seed in range(seed0, seed0 + episodes):
            episode(seed, "safe", t, loss=loss, delay=delay, comm_radius=comm_radius,
                    seconds=seconds, chase_speed=chase_speed)
        rows.append((loss, delay, t))
    return rows


def horizons(episodes: int, seed0: int = 2000) -> list[tuple]:
    rows = []
    for radius in (None, BRIDGED):
        for seconds in (30.0, 60.0, 120.0):
            t = Tally()
            for seed in range(seed0, seed0 + episodes):
                episode(seed, "safe", t, seconds=seconds, comm_radius=radius)
            rows.append((seconds, radius, t))
    return rows


FILL_CURVES = ("circle", "ellipse", "rounded_rectangle", "warehouse_loop", "flower", "peanut")
"""the claims table's uniformly discretized built-ins (`tests/test_claims.py`)"""
FILL_SECONDS = 120.0
"""how long a curve from empty is given to fill [s]"""


def fill_time(curve: str, protocol: str, seed: int, seconds: float = FILL_SECONDS,
              fast: bool = True) -> tuple:
    """A curve from empty, as in the claims' full-curve tests: N robots from seeded random
    starts, referee off; returns (N, time [s] at which the curve first holds N, inf if never,
    whether it ever held more than N). `fast=False`: the reference's per-robot path."""
    n = int(CurveTrackingEnv(curves=curve).capacities[0])
    env = CurveTrackingEnv(curves=curve, n_robots=n, max_cycles=round(seconds / 0.05),
                           protocol=env_protocol(protocol), referee=False)
    policy = ReferencePolicy(env, get("epuck", protocol=protocol), fast=fast)
    obs, _ = env.reset(seed=seed)
    policy.reset()
    full, over = np.inf, False
    while env.agents:
        obs, *_ = env.step(policy(obs))
        held = int((env.record.assigned >= 0).sum())
        over |= held > n
        if held >= n and full == np.inf:
            full = env.record.time
    env.close()
    return n, full, over


def _radio_rows(text: str) -> tuple:
    """--radio-rows 'loss:delay,...' as ((loss, delay), ...)."""
    rows = []
    for item in text.split(","):
        loss, sep, delay = item.partition(":")
        try:
            row = (float(loss), int(delay))
        except ValueError:
            row = None
        if not sep or row is None or not (0.0 <= row[0] < 1.0) or row[1] < 0:
            raise ValueError(f"--radio-rows must be loss:delay,... with loss in [0, 1) and "
                             f"delay >= 0, got {text!r}")
        rows.append(row)
    return tuple(rows)


def _mean(x) -> str:
    return f"{np.mean(x):.2f}" if len(x) else "-"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100, help="episodes per protocol")
    parser.add_argument("--bridged-episodes", type=int, default=20,
                        help=f"episodes per protocol with the radio's range {BRIDGED} m")
    parser.add_argument("--radio-episodes", type=int, default=20,
                        help="episodes per (loss, delay) setting of the safe protocol")
    parser.add_argument("--radio-range", type=float, default=None,
                        help="the radio and sensing range [m] of the radio table (default: the env's)")
    parser.add_argument("--radio-seconds", type=float, default=SECONDS,
                        help="the episode length [s] of the radio table")
    parser.add_argument("--radio-rows", type=str, default=None,
                        help="the radio table's rows as loss:delay,... (default: all of "
                             "RADIO_ROWS), e.g. 0.3:0,0:3")
    parser.add_argument("--chase-speed", type=float, default=None,
                        help="the radio table's gap closing, `Preset.chase_speed` [m/s] (default: "
                             "the e-puck preset's, 0.04; 0: the paper's law)")
    parser.add_argument("--trace-undecided", action="store_true",
                        help="print the admission attempts of each undecided robot of the radio "
                             "table")
    parser.add_argument("--horizon-episodes", type=int, default=20,
                        help="episodes per episode length (30, 60, 120 s) of the safe protocol")
    parser.add_argument("--fill-episodes", type=int, default=4,
                        help="seeds per built-in curve and protocol of the 'curve from empty' table")
    args = parser.parse_args()
    if min(args.episodes, args.bridged_episodes, args.radio_episodes, args.horizon_episodes,
           args.fill_episodes) < 0:
        raise ValueError("--episodes, --bridged-episodes, --radio-episodes, "
                         "--horizon-episodes and --fill-episodes must be >= 0")
    rows_of = RADIO_ROWS if args.radio_rows is None else _radio_rows(args.radio_rows)
    t0 = time.perf_counter()
    print(f"referee off, {SECONDS:.0f} s episodes, two curves N = (5, 4), 12 robots, "
          "joins and leaves\n")
    if args.episodes or args.bridged_episodes:
        print("| protocol | radio range [m] | episodes | episodes over N | over-grants / admissions | "
              "false refusals / refusals | max msgs / 2n | undecided / robots | gap drift [mm] | "
              "order changes |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for protocol, radius, t in rates(args.episodes, args.bridged_episodes):
            rng = "0.5" if radius is None else f"{radius}"
            print(f"| {protocol} | {rng} | {t.episodes} | {t.episodes_over} "
                  f"| {t.over_grants} / {t.admissions} "
                  f"| {t.false_refusals} / {t.refusals} | {max(t.ratios, default=0):.2f} "
                  f"| {t.undecided} / {t.robots} | {1e3 * t.drift:.1f} | {t.order_changes} |")
    if args.radio_episodes:
        rng = "the env's 0.5 m" if args.radio_range is None else f"{args.radio_range} m"
        print(f"\nprotocol 'safe', lossy and delayed radio (hop_timeout = delay + repeats control "
              f"steps, repeats 1 without loss, 2 at 0.1, 3 at 0.3), range {rng}, "
              f"{args.radio_seconds:.0f} s episodes, chase_speed "
              f"{get('epuck').chase_speed if args.chase_speed is None else args.chase_speed} m/s\n")
        print("| loss | delay [steps] | episodes over N | over-grants | undecided / robots | "
              "msgs / 2n mean (max) | mean time to admission [s] | order changes |")
        print("|---|---|---|---|---|---|---|---|")
        traces = []
        for loss, delay, t in radio(args.radio_episodes, args.radio_range, args.radio_seconds,
                                    rows_of=rows_of, chase_speed=args.chase_speed):
            print(f"| {loss} | {delay} | {t.episodes_over} / {t.episodes} | {t.over_grants} "
                  f"| {t.undecided} / {t.robots} | {_mean(t.ratios)} "
                  f"({max(t.ratios, default=0):.2f}) | {_mean(t.waits)} | {t.order_changes} |")
            traces += [(loss, delay) + tr for tr in t.traces]
        if args.trace_undecided:
            print("\nundecided robots' attempts: (start step, end step, asked robot, curve, "
                  "robots on it, outcome, ring messages)")
            for loss, delay, seed, uid, attempts in traces:
                print(f"\nloss {loss}, delay {delay}, seed {seed}, robot {uid}: "
                      f"{len(attempts)} attempts")
                for att in attempts:
                    print(f"  {att}")
    if args.horizon_episodes:
        print("\nprotocol 'safe', longer episodes (the same joins and leaves, the last at 18 s)\n")
        print("| radio range [m] | episode [s] | episodes over N | undecided / robots | "
              "false refusals / refusals |")
        print("|---|---|---|---|---|")
        for seconds, radius, t in horizons(args.horizon_episodes):
            rng = "0.5" if radius is None else f"{radius}"
            print(f"| {rng} | {seconds:.0f} | {t.episodes_over} / {t.episodes} "
                  f"| {t.undecided} / {t.robots} | {t.false_refusals} / {t.refusals} |")
    if args.fill_episodes:
        print(f"\na curve from empty: N robots, referee off, {FILL_SECONDS:.0f} s, seeds "
              f"0-{args.fill_episodes - 1}; time until the curve first holds N [s] (- never)\n")
        print("| curve | N | protocol | times to full [s] | median | never full | over N |")
        print("|---|---|---|---|---|---|---|")
        for curve in FILL_CURVES:
            for protocol in ("safe", "paper"):
                runs = [fill_time(curve, protocol, seed) for seed in range(args.fill_episodes)]
                n = runs[0][0]
                times = [t for _, t, _ in runs]
                shown = ", ".join("-" if t == np.inf else f"{t:.0f}" for t in times)
                med = np.median(times)
                print(f"| {curve} | {n} | {protocol} | {shown} | "
                      f"{'-' if med == np.inf else f'{med:.0f}'} "
                      f"| {sum(t == np.inf for t in times)} | {sum(o for *_, o in runs)} |")
    print(f"\n({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
