"""Rewards: named terms (each <= 0) times configured weights; pure functions of arrays.

A term is one registered function of `RewardInputs` returning (n,) values <= 0, with its default
weight, declared in one place (`term`):

    @rewards.term("heading", weight=0.0)
    def heading(x: rewards.RewardInputs) -> NDArray:
        '''-|sin(heading error)|, for admitted robots'''
        ...

Its weight is then looked up by name: `reward={"heading": 0.5}` in the env config (a
`RewardWeights`), and the env reports it as the info key `reward_heading`. A config takes the
terms registered when it is built. The built-in terms (`TERMS`) are registered the same way, by
name, weight and docstring, but computed together by one compiled kernel (`_builtin`: at n = 10
about 10x faster than the same terms as numpy functions); a registered term is a numpy function.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

DISTANCE_SCALE = 0.1
"""distance [m] at which the distance term reaches -1"""
APPROACH_CLIP = 2.0
"""largest distance [m] the approach term counts"""


@dataclass
class RewardInputs:
    """What the terms read, one row per robot (float64 and bool arrays); not frozen, as
    `curve_env.observations.ObsInputs` (a new one each step, nothing writes to it)."""

    admitted: NDArray[np.bool_]
    """(n,) admitted to its target curve"""
    distance: NDArray[np.float64]
    """(n,) signed distance to the target curve [m]"""
    spacing: NDArray[np.float64]
    """(n,) the target curve's spacing u_d [m]"""
    ring_gap: NDArray[np.float64]
    """(n, 2) arc gaps to the ring neighbours ahead and behind [m]"""
    has_ring: NDArray[np.bool_]
    """(n,) another admitted robot is on that curve"""
    along_speed: NDArray[np.float64]
    """(n,) velocity along the curve's tangent [m/s]"""
    desired_speed: NDArray[np.float64]
    """(n,) desired speed there [m/s]"""
    max_speed: float
    """the robot's top speed [m/s]"""
    contacts: NDArray[np.float64]
    """(n,) robot and wall contacts during the step"""
    sent: NDArray[np.float64]
    """(n,) messages sent during the step"""


@dataclass(frozen=True)
class Term:
    """A registered reward term."""

    name: str
    fn: Callable[[RewardInputs], NDArray[np.float64]] | None
    """the term's function; None for a built-in term (a row of the compiled kernel `_builtin`)"""
    weight: float
    """default weight"""
    doc: str


_REGISTRY: dict[str, Term] = {}


def term(name: str, weight: float) -> Callable:
    """Register the decorated function `fn(RewardInputs) -> (n,) <= 0` as the term `name`
    (an identifier, not taken) with default `weight` (finite, >= 0)."""
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"a reward term's name must be an identifier, got {name!r}")
    if name in _REGISTRY:
        raise ValueError(f"reward term {name!r} is already registered")
    if (isinstance(weight, bool) or not isinstance(weight, (int, float))
            or not math.isfinite(weight) or weight < 0):
        raise ValueError(f"reward term {name!r}: weight must be a finite number >= 0, got {weight!r}")

    def register(fn: Callable[[RewardInputs], NDArray[np.float64]]):
        _REGISTRY[name] = Term(name, fn, float(weight), " ".join((fn.__doc__ or "").split()))
        return fn

    return register


def registered() -> tuple[str, ...]:
    """Names of the registered terms, in registration order."""
    return tuple(_REGISTRY)


class RewardWeights(Mapping):
    """Weights of the reward terms by name (total = sum of weight * term): every term registered
    when it is built, each at its default weight unless given. `weights.distance` and
    `weights["distance"]` read one. Unknown names raise ValueError naming them; `EnvConfig`
    checks that each weight is finite and in [0, MAX_REWARD_WEIGHT]."""

    __slots__ = ("_base", "_extra", "_w")

    def __init__(self, **weights: Any) -> None:
        unknown = sorted(set(weights) - _REGISTRY.keys(), key=str)
        if unknown:
            raise ValueError(f"reward has unknown key(s) {unknown}; allowed: {sorted(_REGISTRY)}")
        w = {n: weights.get(n, t.weight) for n, t in _REGISTRY.items()}
        object.__setattr__(self, "_w", w)
        extra = tuple((n, _REGISTRY[n].fn, v) for n, v in w.items() if _REGISTRY[n].fn is not None)
        object.__setattr__(self, "_extra", extra)
        try:  # the built-in weights for the kernel (a bad value is EnvConfig's to report)
            base = np.array([w[t] for t in TERMS], dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            base = np.full(len(TERMS), np.nan)
        base.setflags(write=False)
        object.__setattr__(self, "_base", base)

    def __getattr__(self, name: str) -> Any:
        try:
            return self._w[name]
        except KeyError:
            raise AttributeError(name) from None

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("RewardWeights is immutable")

    def __getitem__(self, name: str) -> Any:
        return self._w[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._w)

    def __len__(self) -> int:
        return len(self._w)

    def __hash__(self) -> int:
        return hash(tuple(self._w.items()))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, RewardWeights) and self._w == other._w

    def __repr__(self) -> str:
        return f"RewardWeights({', '.join(f'{k}={v!r}' for k, v in self._w.items())})"

    def __reduce__(self):
        return (_weights, (dict(self._w),))


def _weights(values: dict) -> RewardWeights:
    return RewardWeights(**values)


def compute(weights: RewardWeights, x: RewardInputs) -> tuple[NDArray, NDArray]:
    """Total (n,) and the unweighted terms (len(weights), n) in the order of `weights` (the
    built-in terms first, in `TERMS` order); the total adds weight * term in that order."""
    n = x.distance.shape[0]  # the outputs made here: a kernel's own arrays cost boxing
    total, terms = np.empty(n), np.empty((len(TERMS) + len(weights._extra), n))
    _builtin(weights._base, x.admitted, x.distance, x.spacing, x.ring_gap, x.has_ring,
             x.along_speed, x.desired_speed, float(x.max_speed), x.contacts, x.sent, total, terms)
    if not weights._extra:
        return total, terms
    for i, (_, fn, w) in enumerate(weights._extra, start=len(TERMS)):
        terms[i] = fn(x)
        total = total + w * terms[i]
    return total, terms


def builtin_only(weights: RewardWeights) -> NDArray[np.float64] | None:
    """The built-in terms' weights in `TERMS` order (read only) if `weights` weighs no
    registered numpy term (`compute` is then the kernel `_builtin` alone), else None."""
    return None if weights._extra else weights._base


# ------------------------------------------------------------------------ built-in terms
_BUILTIN = (
    ("distance", 1.0, "-min(|distance to the assigned curve|, 1 m) / DISTANCE_SCALE, for admitted robots"),
    ("approach", 0.2, "-min(|distance to the target curve|, APPROACH_CLIP) [m], for robots not (yet) admitted"),
    ("spacing", 1.0, "-shortfall of the smaller ring gap below u_d, over u_d, for admitted robots with a ring"),
    ("speed", 0.5, "-|along-curve speed - desired speed| / v_max, for admitted robots"),
    ("collision", 1.0, "-robot-robot and wall contacts during the step"),
    ("message", 0.01, "-messages sent during the step"),
)
"""name, default weight and meaning of each built-in term, in the order of `_builtin`'s rows"""
for _name, _weight, _doc in _BUILTIN:
    _REGISTRY[_name] = Term(_name, None, _weight, _doc)
TERMS = registered()
"""the built-in terms, in their order"""


@numba.njit(cache=True)
def _builtin(weights, admitted, distance, spacing, ring_gap, has_ring, along_speed,
             desired_speed, max_speed, contacts, sent, total, terms):  # pragma: no cover
    """Into `total` (n,) and rows 0-5 of `terms` (>= 6, n) the total and the built-in terms in
    TERMS order (`_BUILTIN` says what each is; `ring_gap` (n, 2) ahead, behind):
    distance -adm min(|d|, 1) / DISTANCE_SCALE, approach -(1 - adm) min(|d|, APPROACH_CLIP),
    spacing -adm has_ring max(0, u_d - min gap) / u_d, speed -adm |v - v_d| / v_max,
    collision -contacts, message -sent; total = sum of weight * term in TERMS order."""
    n = distance.shape[0]
    for r in range(n):
        adm = 1.0 if admitted[r] else 0.0
        absd = abs(distance[r])
        shortfall = max(0.0, spacing[r] - min(ring_gap[r, 0], ring_gap[r, 1])) / spacing[r]
        terms[0, r] = -adm * min(absd, 1.0) / DISTANCE_SCALE
        terms[1, r] = -(1.0 - adm) * min(absd, APPROACH_CLIP)
        terms[2, r] = -adm * (1.0 if has_ring[r] else 0.0) * shortfall
        terms[3, r] = -adm * abs(along_speed[r] - desired_speed[r]) / max_speed
        terms[4, r] = -contacts[r]
        terms[5, r] = -sent[r]
        acc = 0.0
        for t in range(6):
            acc += weights[t] * terms[t, r]
        total[r] = acc


@numba.njit(cache=True)
def reward_rows(vel, tangent, ring_uid, admitted, target, assigned, robot_contacts,
                wall_contacts, sent_count, along, has_ring, on_assigned, contacts,
                sent):  # pragma: no cover
    """The per-row `RewardInputs` the pipeline's phases before do not give, in one pass into
    the arrays given: `along` speed v . tangent [m/s], `has_ring` (a ring neighbour ahead),
    `on_assigned` (admitted and targeting the admitted curve), `contacts` (robot + wall) and
    `sent` as float64 (the operations of the numpy expressions they replace)."""
    for r in range(along.shape[0]):
        along[r] = vel[r, 0] * tangent[r, 0] + vel[r, 1] * tangent[r, 1]
        has_ring[r] = ring_uid[r, 0] >= 0
        on_assigned[r] = admitted[r] and target[r] == assigned[r]
        contacts[r] = np.float64(robot_contacts[r] + wall_contacts[r])
        sent[r] = np.float64(sent_count[r])
