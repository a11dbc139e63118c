"""Probes of liveness rules for the safe protocol that were tried and not adopted.

    python -m benchmarks.fill_probes --variant none                  # the rules as they are
    python -m benchmarks.fill_probes --variant defer --seeds 2 --seconds 90
    python -m benchmarks.fill_probes --variant strict_entry --curves circle,peanut

A curve from empty (as `benchmarks.admission.fill_time`: N robots from seeded random starts,
referee off, protocol 'safe') on the per-robot path (`ReferencePolicy(env, fast=False)`), with
one rule of `baselines.admission.RobotProtocol` patched for the run; prints the time [s] at
which each curve first holds N ("-": never within `--seconds`, "!": it held more than N).
docs/admission.md ("What was tried to fill faster") has the figures. Variants:

- `none`: the rules as they are;
- `defer`: a ring robot locked by another pass (not its own) holds the requests it gets (at
  most N - 1) and starts one pass for all of them when its lock ends; requesters wait twice as
  long for a reply;
- `strict_entry`: requesters ask only ring robots within 0.04 m of the curve (below the env's
  `claim_tolerance`, so never one still approaching it) and forget a "not on the curve" answer
  after 0.5 s instead of `reply_timeout`;
- `spread`: a spacing term (rate 1 /s) that spreads a chain's gaps up to 0.9 R (R the radio's
  range), so the ring becomes a loop, which any robot can count, once n >= L / (0.9 R).

These patch the oracle for a measurement only; none is a rule of the protocol.
"""

from __future__ import annotations

import argparse
import os

for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np

from baselines import admission as adm
from baselines import controller as law
from baselines.presets import get
from benchmarks.admission import FILL_CURVES, fill_time
from curve_env.env import CurveTrackingEnv
from curve_env.spaces import Message, MsgType

VARIANTS = ("none", "defer", "strict_entry", "spread")
SPREAD_CAP = 0.9
"""spread: the largest gap a chain spreads to, as a fraction of the radio's range"""
SPREAD_RATE = 1.0
"""spread: the rate at which the spacing term closes a gap difference [1/s]"""


def _defer() -> None:
    request, step, wait = (adm.RobotProtocol._safe_request, adm.RobotProtocol.step,
                           adm.RobotProtocol._reply_wait)

    def held_request(self, v, now, k):
        if (v.admitted and abs(v.distance) <= self.claim_tolerance and self._locked(v, now)
                and self.origin_at is None):
            held = self.__dict__.setdefault("held", [])
            if k not in held and len(held) < self._capacity(v) - 1:
                held.append(k)
                return None
        return request(self, v, now, k)

    def held_step(self, v, now):
        decision = step(self, v, now)
        held = self.__dict__.get("held")
        if held and v.admitted and not self._locked(v, now):
            k, rest = held[0], held[1:]
            self.held = []
            request(self, v, now, k)
            if self.origin_at is not None:
                self.queued = rest
            else:
                for uid in rest:
                    self._send(Message(MsgType.REPLY, to=uid, uid_k=uid, uid_j=v.uid, b1=True))
        return decision

    adm.RobotProtocol._safe_request = held_request
    adm.RobotProtocol.step = held_step
    adm.RobotProtocol._reply_wait = lambda self: 2.0 * wait(self)


def _strict_entry() -> None:
    adm.ENTRY_OFFSET = 0.04
    seek = adm.RobotProtocol._seek

    def short_memory_seek(self, v, now):
        self.off_curve = {u: t for u, t in self.off_curve.items() if now - t < 0.5}
        return seek(self, v, now)

    adm.RobotProtocol._seek = short_memory_seek


def _spread(comm_radius: float, b: float) -> None:
    spacing = law.spacing_force

    def spreading_force(K_u, u_d, ring_gap, tangent, active):
        cap = np.maximum(SPREAD_CAP * comm_radius, u_d)[:, None]
        # a gap out of reach counts as the cap: the chain's end robots pull away from their
        # robots inside until those gaps reach it; gaps below u_d are f_q's
        gap = np.where(ring_gap > comm_radius, cap, np.maximum(ring_gap, u_d[:, None]))
        push = 0.5 * (gap[:, 0] - gap[:, 1])
        extra = np.where(np.asarray(active)[:, None], b * SPREAD_RATE * push[:, None] * tangent, 0.0)
        return spacing(K_u, u_d, ring_gap, tangent, active) + extra

    law.spacing_force = spreading_force


def fill(curve: str, seed: int, seconds: float) -> str:
    """Time to full [s] of `curve` from empty, '-' if never, with '!' if it held more than N
    (`benchmarks.admission.fill_time` on the per-robot path, where the patches act)."""
    _, full, over = fill_time(curve, "safe", seed, seconds, fast=False)
    return ("-" if full == np.inf else f"{full:.0f}") + ("!" if over else "")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--variant", choices=VARIANTS, default="none")
    parser.add_argument("--seeds", type=int, default=2, help="seeds 0 .. seeds - 1")
    parser.add_argument("--seconds", type=float, default=90.0)
    parser.add_argument("--curves", default="circle,ellipse,flower,peanut",
                        help=f"comma-separated, of {', '.join(FILL_CURVES)}")
    args = parser.parse_args()
    curves = args.curves.split(",")
    if args.seeds < 1 or args.seconds <= 0 or any(c not in FILL_CURVES for c in curves):
        parser.error("--seeds must be >= 1, --seconds > 0, --curves among the fill curves")
    if args.variant == "defer":
        _defer()
    elif args.variant == "strict_entry":
        _strict_entry()
    elif args.variant == "spread":
        _spread(CurveTrackingEnv().cfg.comm_radius, get("epuck").b)
    for curve in curves:
        times = [fill(curve, seed, args.seconds) for seed in range(args.seeds)]
        print(f"{curve:18s} {' '.join(times)}", flush=True)


if __name__ == "__main__":
    main()
