"""Observation layout and action encoding: the contract between the env and every policy.

Observation (float32, robot frame: x along the heading, y to the left)
=====================================================================

Fields are laid out in this order; `ObsLayout` gives each a slice, so code reads
`obs[..., layout["curve_distance"]]` instead of magic indices. K = neighbours, P = preview
points, C = curve slots, B = inbox slots (all set by the env config).

| field | size | meaning | unit |
|---|---|---|---|
| velocity | 2 | own velocity (forward, left) | m/s |
| angular_velocity | 1 | own yaw rate | rad/s |
| curve_distance | 1 | signed distance to the target curve, > 0 outside | m |
| curve_point | 2 | closest point of the target curve | m |
| curve_tangent | 2 | unit tangent there (direction of travel) | - |
| curve_curvature | 1 | signed curvature there | 1/m |
| desired_speed | 1 | desired along-curve speed times the speed profile at u* | m/s |
| spacing | 1 | the target curve's spacing u_d | m |
| ring_gap | 2 | arc gap to the admitted robot ahead / behind on the target curve (L if alone or none, clipped) | m |
| ring_uid | 2 | UID of that robot ahead / behind, -1 if none | - |
| preview | 2P | points of the target curve at u* + preview_distances | m |
| neighbours | 8K | per slot: present, rel x, rel y, rel vx, rel vy, uid, assigned curve (-1 none), admitted | m, m/s |
| curves | 5C | per curve slot: present, signed distance, unit bearing x, y to its closest point, refused | m |
| status | 4 | admitted (0/1), own uid, target curve (-1 none), assigned curve (-1 none) | - |
| inbox | 7B | per message: present, type, sender uid, uid_k, uid_j, b0, b1 | - |
| implicit_f | 1 | an implicit target curve's own f at the robot, signed > 0 outside (paper eq. 5); 0 for other kinds | f's unit |
| implicit_grad | 2 | grad f there (forward, left); 0 for other kinds | f's unit / m |

Neighbours are the K nearest robots within the sensing radius, nearest first; absent slots are
all zeros with uid and curve -1. `implicit_f` and `implicit_grad` are clipped at +-`MAX_FIELD`
(far beyond their values in the arena for the built-ins). The target curve is the assigned one once admitted, else the one
the robot's last action chose, else the nearest.

Action (float32 Box [-1, 1]^9)
==============================

| index | meaning |
|---|---|
| 0, 1 | motion: unicycle (v / v_max, omega / omega_max); holonomic (ax, ay) / a_max |
| 2 | target curve: C + 1 bins, the lowest = none |
| 3 | message type: 5 bins = none, request, reply, ring, claim |
| 4 | recipient uid: max_robots + 1 bins, the lowest = none |
| 5, 6 | message fields uid_k, uid_j (same encoding) |
| 7, 8 | message bits b0, b1 (> 0 means 1) |

Message semantics (paper, Section IV): `request` from k to an admitted robot j (uid_k = k);
`reply` from j to k with bits (on curve, allowed) as in Algorithm 1; `ring` along the robots of a
curve with (uid_k, uid_j, m = b0) as in Algorithm 2; `claim` takes a place on an empty stretch of
the target curve when no admitted robot of it is within the communication radius.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

import numba
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

ACTION_DIM = 9
MOTION = slice(0, 2)
TARGET, MSG_TYPE, MSG_TO, MSG_K, MSG_J, MSG_B0, MSG_B1 = range(2, 9)
NEIGHBOUR_FIELDS = ("present", "x", "y", "vx", "vy", "uid", "curve", "admitted")
CURVE_FIELDS = ("present", "distance", "bearing_x", "bearing_y", "refused")
INBOX_FIELDS = ("present", "type", "sender", "uid_k", "uid_j", "b0", "b1")
STATUS_FIELDS = ("admitted", "uid", "target", "assigned")
MAX_FIELD = 1e3
"""clip of `implicit_f` and `implicit_grad` (f's unit, per m)"""


class MsgType(IntEnum):
    """Kinds of admission message (paper, Algorithms 1 and 2)."""

    NONE = 0
    REQUEST = 1
    REPLY = 2
    RING = 3
    CLAIM = 4


@dataclass(frozen=True)
class Message:
    """One outgoing message; uids are indices into `possible_agents` (-1 = none)."""

    type: MsgType = MsgType.NONE
    to: int = -1
    uid_k: int = -1
    uid_j: int = -1
    b0: bool = False
    b1: bool = False


@dataclass(frozen=True)
class DecodedActions:
    """A batch of decoded actions, one row per robot."""

    motion: NDArray[np.float64]  # (n, 2) in [-1, 1]
    target: NDArray[np.int64]  # (n,) curve index, -1 none
    msg_type: NDArray[np.int64]  # (n,) MsgType values
    to: NDArray[np.int64]  # (n,) recipient uid, -1 none
    uid_k: NDArray[np.int64]  # (n,)
    uid_j: NDArray[np.int64]  # (n,)
    b0: NDArray[np.bool_]  # (n,)
    b1: NDArray[np.bool_]  # (n,)


@numba.njit(cache=True)
def _decode(a, n_target, n_type, n_uid):  # pragma: no cover
    """Clip (n, 9) actions to [-1, 1]; motion (n, 2), the five binned fields (5, n) as bin - 1
    (bin for the message type) and the two bits (2, n). A field of B bins decodes x in [-1, 1]
    to bin clip(floor((x + 1) / 2 * B), 0, B - 1)."""
    n = a.shape[0]
    motion = np.empty((n, 2))
    bins = np.empty((5, n), dtype=np.int64)
    bits = np.empty((2, n), dtype=np.bool_)
    sizes = (n_target, n_type, n_uid, n_uid, n_uid)
    for r in range(n):
        for c in range(2):
            motion[r, c] = min(max(a[r, c], -1.0), 1.0)
        for f in range(5):
            x = min(max(a[r, TARGET + f], -1.0), 1.0)
            b = min(max(math.floor((x + 1.0) * 0.5 * sizes[f]), 0.0), sizes[f] - 1.0)
            bins[f, r] = np.int64(b) - (0 if f == 1 else 1)
        bits[0, r] = min(max(a[r, MSG_B0], -1.0), 1.0) > 0.0
        bits[1, r] = min(max(a[r, MSG_B1], -1.0), 1.0) > 0.0
    return motion, bins, bits


@dataclass(frozen=True)
class ActionCodec:
    """Encodes and decodes the flat action for a given number of curves and robot slots."""

    n_curves: int
    max_robots: int

    def decode(self, actions: NDArray) -> DecodedActions:
        """Decode (n, 9) actions in [-1, 1] (values outside are clipped first)."""
        a = np.asarray(actions, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != ACTION_DIM:
            raise ValueError(f"actions must have shape (n, {ACTION_DIM}), got {a.shape}")
        motion, bins, bits = _decode(a, float(self.n_curves + 1), float(len(MsgType)),
                                     float(self.max_robots + 1))
        return DecodedActions(motion=motion, target=bins[0], msg_type=bins[1], to=bins[2],
                              uid_k=bins[3], uid_j=bins[4], b0=bits[0], b1=bits[1])

    @staticmethod
    def bin_centres(n_bins: int) -> NDArray[np.float64]:
        """(n_bins,) the value in [-1, 1] encoding each bin: -1 + (2 b + 1) / n_bins."""
        return -1.0 + (2.0 * np.arange(n_bins, dtype=np.float64) + 1.0) / n_bins

    def encode_many(self, motion: NDArray, target: NDArray, msg_type: NDArray, to: NDArray,
                    uid_k: NDArray, uid_j: NDArray, b0: NDArray, b1: NDArray) -> NDArray[np.float32]:
        """`encode` for n robots at once: motion (n, 2), the rest (n,) (target, to, uid_k, uid_j:
        -1 none; msg_type: MsgType values; b0, b1: bools)."""
        n_uid = self.max_robots + 1
        target_c, type_c, uid_c = (self.bin_centres(self.n_curves + 1),
                                   self.bin_centres(len(MsgType)), self.bin_centres(n_uid))
        out = np.empty((len(motion), ACTION_DIM), dtype=np.float64)
        out[:, MOTION] = np.clip(motion, -1.0, 1.0)
        out[:, TARGET] = target_c[np.asarray(target, dtype=np.int64) + 1]
        out[:, MSG_TYPE] = type_c[np.asarray(msg_type, dtype=np.int64)]
        for col, uid in ((MSG_TO, to), (MSG_K, uid_k), (MSG_J, uid_j)):
            out[:, col] = uid_c[np.asarray(uid, dtype=np.int64) + 1]
        out[:, MSG_B0] = np.where(b0, 1.0, -1.0)
        out[:, MSG_B1] = np.where(b1, 1.0, -1.0)
        return out.astype(np.float32)

    def encode(
        self, motion: NDArray | tuple[float, float], target: int = -1, message: Message | None = None
    ) -> NDArray[np.float32]:
        """One robot's action: motion in [-1, 1]^2, a target curve and an optional message."""
        m = message or Message()
        n_uid = self.max_robots + 1
        out = np.empty(ACTION_DIM, dtype=np.float64)
        out[MOTION] = np.clip(np.asarray(motion, dtype=np.float64), -1.0, 1.0)
        # the centre of bin b of B bins, -1 + (2 b + 1) / B, in Python floats (one robot per call)
        out[TARGET:MSG_J + 1] = [
            -1.0 + (2.0 * (int(target) + 1) + 1.0) / (self.n_curves + 1),
            -1.0 + (2.0 * int(m.type) + 1.0) / len(MsgType),
            -1.0 + (2.0 * (int(m.to) + 1) + 1.0) / n_uid,
            -1.0 + (2.0 * (int(m.uid_k) + 1) + 1.0) / n_uid,
            -1.0 + (2.0 * (int(m.uid_j) + 1) + 1.0) / n_uid,
        ]
        out[MSG_B0] = 1.0 if m.b0 else -1.0
        out[MSG_B1] = 1.0 if m.b1 else -1.0
        return out.astype(np.float32)

    def decode_one(self, action: NDArray) -> tuple[NDArray, int, Message]:
        """Inverse of `encode`: (motion (2,), target, Message)."""
        d = self.decode(np.asarray(action, dtype=np.float64).reshape(1, ACTION_DIM))
        msg = Message(
            type=MsgType(int(d.msg_type[0])),
            to=int(d.to[0]),
            uid_k=int(d.uid_k[0]),
            uid_j=int(d.uid_j[0]),
            b0=bool(d.b0[0]),
            b1=bool(d.b1[0]),
        )
        return d.motion[0].copy(), int(d.target[0]), msg


def action_space() -> spaces.Box:
    """The flat action space shared by all robots."""
    return spaces.Box(-1.0, 1.0, shape=(ACTION_DIM,), dtype=np.float32)


@dataclass(frozen=True)
class ObsLayout:
    """Named slices into the observation vector, with the finite bounds of each field."""

    n_neighbours: int
    n_preview: int
    n_curves: int
    n_inbox: int
    max_robots: int
    max_distance: float = 4.0  # clip for distances and positions [m]
    max_speed: float = 1.0  # clip for speeds [m/s]
    max_omega: float = 20.0  # clip for yaw rates [rad/s]
    max_curvature: float = 100.0  # clip for curvature [1/m]
    slices: dict[str, slice] = field(init=False, repr=False, compare=False)
    low: NDArray[np.float32] = field(init=False, repr=False, compare=False)
    high: NDArray[np.float32] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        d, v, uid = self.max_distance, self.max_speed, float(max(self.max_robots - 1, 1))
        nc = float(self.n_curves - 1)
        nb = [(0.0, 1.0), (-d, d), (-d, d), (-2 * v, 2 * v), (-2 * v, 2 * v), (-1.0, uid),
              (-1.0, nc), (0.0, 1.0)]
        cb = [(0.0, 1.0), (-d, d), (-1.0, 1.0), (-1.0, 1.0), (0.0, 1.0)]
        ib = [(0.0, 1.0), (0.0, float(len(MsgType) - 1)), (-1.0, uid), (-1.0, uid), (-1.0, uid),
              (0.0, 1.0), (0.0, 1.0)]
        fields = [
            ("velocity", [(-v, v)] * 2),
            ("angular_velocity", [(-self.max_omega, self.max_omega)]),
            ("curve_distance", [(-d, d)]),
            ("curve_point", [(-d, d)] * 2),
            ("curve_tangent", [(-1.0, 1.0)] * 2),
            ("curve_curvature", [(-self.max_curvature, self.max_curvature)]),
            ("desired_speed", [(0.0, v)]),
            ("spacing", [(0.0, d)]),
            ("ring_gap", [(0.0, d)] * 2),
            ("ring_uid", [(-1.0, uid)] * 2),
            ("preview", [(-d, d)] * (2 * self.n_preview)),
            ("neighbours", nb * self.n_neighbours),
            ("curves", cb * self.n_curves),
            ("status", [(0.0, 1.0), (0.0, uid), (-1.0, nc), (-1.0, nc)]),
            ("inbox", ib * self.n_inbox),
            ("implicit_f", [(-MAX_FIELD, MAX_FIELD)]),
            ("implicit_grad", [(-MAX_FIELD, MAX_FIELD)] * 2),
        ]
        slices, lows, highs, start = {}, [], [], 0
        for name, bounds in fields:
            slices[name] = slice(start, start + len(bounds))
            start += len(bounds)
            lows += [b[0] for b in bounds]
            highs += [b[1] for b in bounds]
        object.__setattr__(self, "slices", slices)
        object.__setattr__(self, "low", np.asarray(lows, dtype=np.float32))
        object.__setattr__(self, "high", np.asarray(highs, dtype=np.float32))

    @property
    def size(self) -> int:
        """Length D of the observation vector."""
        return int(self.low.shape[0])

    def __getitem__(self, name: str) -> slice:
        return self.slices[name]

    def space(self) -> spaces.Box:
        """The observation space (finite bounds)."""
        return spaces.Box(self.low, self.high, dtype=np.float32)

    def neighbours(self, obs: NDArray) -> NDArray:
        """(..., K, 8) view of the neighbour slots (fields in NEIGHBOUR_FIELDS order)."""
        return obs[..., self["neighbours"]].reshape(*obs.shape[:-1], self.n_neighbours, 8)

    def curves(self, obs: NDArray) -> NDArray:
        """(..., C, 5) view of the curve slots (fields in CURVE_FIELDS order)."""
        return obs[..., self["curves"]].reshape(*obs.shape[:-1], self.n_curves, 5)

    def inbox(self, obs: NDArray) -> NDArray:
        """(..., B, 7) view of the inbox (fields in INBOX_FIELDS order)."""
        return obs[..., self["inbox"]].reshape(*obs.shape[:-1], self.n_inbox, 7)

    def preview(self, obs: NDArray) -> NDArray:
        """(..., P, 2) preview points in the robot frame [m]."""
        return obs[..., self["preview"]].reshape(*obs.shape[:-1], self.n_preview, 2)
