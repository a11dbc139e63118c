"""Rewards: named terms (each <= 0) times configured weights; pure functions of arrays.

A term is one registered function of `RewardInputs` returning (n,) values <= 0, with its default
weight, declared in one place (`term`):

    @rewards.term("heading", weight=0.0)
    def heading(x: rewards.RewardInputs) -> NDArray:
        '''-|sin(heading error)|, for admitted robots'''
        ...

Its weight is then looked up by name: `reward={"heading": 0.5}` in the env config (a
`RewardWeights`), and the env reports it as the info key `reward_heading`. The built-in terms
are `TERMS`; a config takes the terms registered when it is built.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

DISTANCE_SCALE = 0.1
"""distance [m] at which the distance term reaches -1"""
APPROACH_CLIP = 2.0
"""largest distance [m] the approach term counts"""


@dataclass(frozen=True)
class RewardInputs:
    """What the terms read, one row per robot (float64 and bool arrays)."""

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
    fn: Callable[[RewardInputs], NDArray[np.float64]]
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


def describe(name: str) -> str:
    """The docstring of term `name`."""
    return _REGISTRY[name].doc


class RewardWeights(Mapping):
    """Weights of the reward terms by name (total = sum of weight * term): every term registered
    when it is built, each at its default weight unless given. `weights.distance` and
    `weights["distance"]` read one. Unknown names raise ValueError naming them; `EnvConfig`
    checks that each weight is finite and in [0, MAX_REWARD_WEIGHT]."""

    __slots__ = ("_w",)

    def __init__(self, **weights: Any) -> None:
        unknown = sorted(set(weights) - _REGISTRY.keys(), key=str)
        if unknown:
            raise ValueError(f"reward has unknown key(s) {unknown}; allowed: {sorted(_REGISTRY)}")
        object.__setattr__(self, "_w", {n: weights.get(n, t.weight) for n, t in _REGISTRY.items()})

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
    """Total (n,) and the unweighted terms (len(weights), n) in the order of `weights`; the total
    adds weight * term in that order."""
    n = x.distance.shape[0]
    terms = np.empty((len(weights), n))
    total = np.zeros(n)
    for i, (name, w) in enumerate(weights.items()):
        terms[i] = _REGISTRY[name].fn(x)
        total = total + w * terms[i]
    return total, terms


# ------------------------------------------------------------------------ built-in terms
def _admitted(x: RewardInputs) -> NDArray[np.float64]:
    return x.admitted.astype(np.float64)


@term("distance", weight=1.0)
def distance(x: RewardInputs) -> NDArray[np.float64]:
    """-min(|distance to the assigned curve|, 1 m) / DISTANCE_SCALE, for admitted robots"""
    return -_admitted(x) * np.minimum(np.abs(x.distance), 1.0) / DISTANCE_SCALE


@term("approach", weight=0.2)
def approach(x: RewardInputs) -> NDArray[np.float64]:
    """-min(|distance to the target curve|, APPROACH_CLIP) [m], for robots not (yet) admitted"""
    return -(1.0 - _admitted(x)) * np.minimum(np.abs(x.distance), APPROACH_CLIP)


@term("spacing", weight=1.0)
def spacing(x: RewardInputs) -> NDArray[np.float64]:
    """-shortfall of the smaller ring gap below u_d, over u_d, for admitted robots with a ring"""
    gap = np.minimum(x.ring_gap[:, 0], x.ring_gap[:, 1])
    shortfall = np.maximum(0.0, x.spacing - gap) / x.spacing
    return -_admitted(x) * x.has_ring.astype(np.float64) * shortfall


@term("speed", weight=0.5)
def speed(x: RewardInputs) -> NDArray[np.float64]:
    """-|along-curve speed - desired speed| / v_max, for admitted robots"""
    return -_admitted(x) * np.abs(x.along_speed - x.desired_speed) / x.max_speed


@term("collision", weight=1.0)
def collision(x: RewardInputs) -> NDArray[np.float64]:
    """-robot-robot and wall contacts during the step"""
    return -x.contacts


@term("message", weight=0.01)
def message(x: RewardInputs) -> NDArray[np.float64]:
    """-messages sent during the step"""
    return -x.sent


TERMS = registered()
"""the built-in terms, in their order"""
