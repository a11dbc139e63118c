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

Bounds are what the values can reach in the env's config (`ObsLayout.for_config`): distances
and curve points the diagonal of the arena and curves, curvature 1 / the smallest curvature
radius, ring gaps the longest curve L, spacing the largest u_d, neighbours the sensing radius,
speeds and yaw rates SPEED_MARGIN x the robot's limits, the desired speed v_d x the largest
speed-profile value. `ObsLayout.scale` gives each element's characteristic size and
`ObsLayout.normalize` the normalised observation (`obs_mode="normalized"`, all in [-1, 1]).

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
from collections import OrderedDict
from dataclasses import dataclass, field
from enum import IntEnum
from typing import TYPE_CHECKING

import numba
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from curve_env.config import OBS_MODES
from curve_env.robot import RobotParams

if TYPE_CHECKING:
    from curve_env.config import EnvConfig
    from curve_env.curves import Curve
    from curve_env.tasks import Tasks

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


@dataclass(slots=True)
class DecodedActions:
    """A batch of decoded actions, one row per robot (not frozen: made every step, and a
    frozen dataclass sets each field through `object.__setattr__`; slotted: no `__dict__`)."""

    motion: NDArray[np.float64]  # (n, 2) in [-1, 1]
    target: NDArray[np.int64]  # (n,) curve index, -1 none
    msg_type: NDArray[np.int64]  # (n,) MsgType values
    to: NDArray[np.int64]  # (n,) recipient uid, -1 none
    uid_k: NDArray[np.int64]  # (n,)
    uid_j: NDArray[np.int64]  # (n,)
    b0: NDArray[np.bool_]  # (n,)
    b1: NDArray[np.bool_]  # (n,)


@numba.njit(cache=True)
def _decode(a, n_target, n_type, n_uid, motion, bins, bits):  # pragma: no cover
    """Clip (n, 9) actions to [-1, 1]; into motion (n, 2), the five binned fields (5, n) as
    bin - 1 (bin for the message type) and the two bits (2, n); returns whether every value of
    `a` is finite. A field of B bins decodes x in [-1, 1] to bin clip(floor((x + 1) / 2 * B),
    0, B - 1). `a` float32 or float64: a float32 value is widened exactly to float64 before any
    arithmetic, so both give the same bits. The outputs are the caller's: a kernel's own arrays
    cost boxing."""
    n = a.shape[0]
    sizes = (n_target, n_type, n_uid, n_uid, n_uid)
    finite = True
    for r in range(n):
        for c in range(a.shape[1]):
            finite = finite and math.isfinite(a[r, c])
        for c in range(2):
            motion[r, c] = min(max(a[r, c], -1.0), 1.0)
        for f in range(5):
            x = min(max(a[r, TARGET + f], -1.0), 1.0)
            b = min(max(math.floor((x + 1.0) * 0.5 * sizes[f]), 0.0), sizes[f] - 1.0)
            bins[f, r] = np.int64(b) - (0 if f == 1 else 1)
        bits[0, r] = min(max(a[r, MSG_B0], -1.0), 1.0) > 0.0
        bits[1, r] = min(max(a[r, MSG_B1], -1.0), 1.0) > 0.0
    return finite


@dataclass(frozen=True)
class ActionCodec:
    """Encodes and decodes the flat action for a given number of curves and robot slots."""

    n_curves: int
    max_robots: int

    def __post_init__(self) -> None:
        # the bin counts of the target, message type and uid fields, as `_decode` takes them
        object.__setattr__(self, "_sizes", (float(self.n_curves + 1), float(len(MsgType)),
                                            float(self.max_robots + 1)))

    def decode(self, actions: NDArray) -> DecodedActions:
        """Decode (n, 9) actions in [-1, 1] (values outside are clipped first)."""
        return self._decoded(actions)[0]

    def decode_finite(self, actions: NDArray) -> DecodedActions | None:
        """`decode`, or None if `actions` holds a NaN or an infinity."""
        dec, finite = self._decoded(actions)
        return dec if finite else None

    def _decoded(self, actions: NDArray) -> tuple[DecodedActions, bool]:
        """(`decode`, whether every value of `actions` is finite)."""
        a = actions  # float32 or float64 arrays as they are (`_decode` widens float32 exactly)
        if not (isinstance(a, np.ndarray) and (a.dtype == np.float32 or a.dtype == np.float64)):
            a = np.asarray(a, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != ACTION_DIM:
            raise ValueError(f"actions must have shape (n, {ACTION_DIM}), got {a.shape}")
        n = a.shape[0]
        motion, bins, bits = (np.empty((n, 2)), np.empty((5, n), dtype=np.int64),
                              np.empty((2, n), dtype=np.bool_))
        finite = _decode(a, *self._sizes, motion, bins, bits)
        return DecodedActions(motion=motion, target=bins[0], msg_type=bins[1], to=bins[2],
                              uid_k=bins[3], uid_j=bins[4], b0=bits[0], b1=bits[1]), finite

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


LENGTH_SCALE = 0.25
"""characteristic length [m] (the default spacing u_d): `ObsLayout.scale` divides positions,
distances and gaps by it"""
FINE_DISTANCE = 0.02
"""training's motion view (`training.vec_env.ObsTransform`) appends tanh(curve distance /
FINE_DISTANCE) [m] for millimetre resolution near the curve"""
NORMALIZED_DISTANCE = 0.001
"""characteristic size of the signed curve distance in the normalised observation [m]: robots
settled on the curve sit 0.27 mm (reference controller) to 0.34 mm (trained PPO, 0.9 mm at
worst) off it, which reads 0.2-0.5 there; 1 cm reads 0.91, the 5 cm claim tolerance 0.98 (the
coarse distance is in `curve_point`, at LENGTH_SCALE)"""
SPEED_MARGIN = 3.0
"""bound of observed speeds and yaw rates over the robot's own limits: robots pinched between
others are pushed up to about 2.5 x their top speed (`curve_env.physics`)"""


@dataclass(frozen=True)
class ObsRanges:
    """What observed values can reach (bounds) and their characteristic sizes (scales).

    The defaults are loose bounds for layouts built without a config; `for_config` gives the
    bounds one env's values can actually reach."""

    distance: float = 4.0
    """bound of |distance| to a curve and of the robot-frame coordinates of curve points [m]"""
    ring_gap: float = 4.0
    """bound of the ring gaps: the longest curve, L [m]"""
    spacing: float = 4.0
    """bound of the spacing u_d [m]"""
    neighbour_distance: float = 4.0
    """bound of a neighbour's relative coordinates: the sensing radius [m]"""
    speed: float = 1.0
    """bound of the own velocity's components [m/s] (relative velocities: twice it)"""
    omega: float = 20.0
    """bound of the own yaw rate [rad/s]"""
    curvature: float = 100.0
    """bound of |curvature|: 1 / the smallest curvature radius [1/m]"""
    desired_speed: float = 1.0
    """bound of the desired speed times the speed profile [m/s]"""
    speed_scale: float = RobotParams().max_speed
    """characteristic speed: the robot's top speed [m/s]"""
    omega_scale: float = RobotParams().max_omega
    """characteristic yaw rate: the robot's top turn rate [rad/s]"""

    @classmethod
    def for_config(cls, cfg: EnvConfig, tasks: Tasks) -> ObsRanges:
        """The tight bounds of an env made of `cfg` and its loaded `tasks`."""
        boxes = np.array([c.bounds for c in tasks.curves] + [(0.0, 0.0, *cfg.arena)])
        extent = boxes[:, 2:].max(axis=0) - boxes[:, :2].min(axis=0)
        diagonal = float(np.hypot(*extent))  # any two points of arena and curves
        robot = cfg.robot
        top = robot.max_speed if cfg.actuation == "unicycle" else robot.holonomic_max_speed
        kmax = max(0.0 if math.isinf(c.min_radius) else 1.0 / c.min_radius for c in tasks.curves)
        profile = max(_max_speed_scale(c) for c in tasks.curves)
        return cls(distance=diagonal, ring_gap=float(tasks.lengths.max()),
                   spacing=float(tasks.spacings.max()),
                   neighbour_distance=min(cfg.sensing_radius, diagonal),
                   speed=SPEED_MARGIN * top, omega=SPEED_MARGIN * robot.max_omega,
                   curvature=kmax, desired_speed=cfg.desired_speed * profile,
                   speed_scale=robot.max_speed, omega_scale=robot.max_omega)


def _outward(bound: NDArray[np.float64], towards: float) -> NDArray[np.float32]:
    """`bound` in float32, rounded away from the inside so that no float64 value within the
    bound is clipped by the float32 one."""
    out = bound.astype(np.float32)
    inside = out > bound if towards < 0 else out < bound
    out[inside] = np.nextafter(out[inside], np.float32(towards))
    return out


def _max_speed_scale(curve: Curve) -> float:
    """Largest value of the curve's speed profile: at its knots or vertices (a callable
    profile is known at the vertices only)."""
    s = float(curve.speed_scale(curve.arc[:-1]).max())
    knots = curve.to_spec().get("speed_profile")
    return max(s, max(k[1] for k in knots)) if knots else s


@dataclass(frozen=True)
class ObsLayout:
    """Named slices into the observation vector, with each element's bounds and scale.

    `scale` (D,) multiplies each element to O(1): lengths by 1 / LENGTH_SCALE, speeds by
    1 / top speed, yaw rates by 1 / top turn rate, curvature by LENGTH_SCALE, ids by 1 / their
    largest value; flags, unit vectors and bits by 1. `normalize` is the normalised
    observation: x * scale, passed through softsign x / (1 + |x|) for the lengths, speeds and
    curvature (`squash`), with the curve distance at NORMALIZED_DISTANCE instead of LENGTH_SCALE;
    every element then lies in [-1, 1]."""

    n_neighbours: int
    n_preview: int
    n_curves: int
    n_inbox: int
    max_robots: int
    ranges: ObsRanges = ObsRanges()
    slices: dict[str, slice] = field(init=False, repr=False, compare=False)
    low: NDArray[np.float32] = field(init=False, repr=False, compare=False)
    high: NDArray[np.float32] = field(init=False, repr=False, compare=False)
    scale: NDArray[np.float32] = field(init=False, repr=False, compare=False)
    squash: NDArray[np.bool_] = field(init=False, repr=False, compare=False)
    norm_scale: NDArray[np.float32] = field(init=False, repr=False, compare=False)

    @classmethod
    def for_config(cls, cfg: EnvConfig, tasks: Tasks) -> ObsLayout:
        """The layout of an env made of `cfg` and its loaded `tasks`, with tight bounds."""
        return cls(n_neighbours=cfg.n_neighbours, n_preview=len(cfg.preview_distances),
                   n_curves=cfg.max_curves, n_inbox=cfg.n_inbox,
                   max_robots=max(cfg.max_robots, 1), ranges=ObsRanges.for_config(cfg, tasks))

    def __post_init__(self) -> None:
        r = self.ranges
        d, v, uid = r.distance, r.speed, float(max(self.max_robots - 1, 1))
        nc = float(self.n_curves - 1)
        L, vs = 1.0 / LENGTH_SCALE, 1.0 / r.speed_scale  # length and speed scales
        ids, cs = 1.0 / uid, 1.0 / max(nc, 1.0)  # id and curve-index scales
        flag = (0.0, 1.0, 1.0, False)
        nd = r.neighbour_distance
        # per element: (low, high, scale, squash)
        nb = [flag, (-nd, nd, L, True), (-nd, nd, L, True), (-2 * v, 2 * v, vs, True),
              (-2 * v, 2 * v, vs, True), (-1.0, uid, ids, False), (-1.0, nc, cs, False), flag]
        cb = [flag, (-d, d, L, True), (-1.0, 1.0, 1.0, False), (-1.0, 1.0, 1.0, False), flag]
        ib = [flag, (0.0, float(len(MsgType) - 1), 1.0 / (len(MsgType) - 1), False),
              (-1.0, uid, ids, False), (-1.0, uid, ids, False), (-1.0, uid, ids, False),
              flag, flag]
        fields = [
            ("velocity", [(-v, v, vs, True)] * 2),
            ("angular_velocity", [(-r.omega, r.omega, 1.0 / r.omega_scale, True)]),
            ("curve_distance", [(-d, d, L, True)]),
            ("curve_point", [(-d, d, L, True)] * 2),
            ("curve_tangent", [(-1.0, 1.0, 1.0, False)] * 2),
            ("curve_curvature", [(-r.curvature, r.curvature, LENGTH_SCALE, True)]),
            ("desired_speed", [(0.0, r.desired_speed, vs, True)]),
            ("spacing", [(0.0, r.spacing, L, True)]),
            ("ring_gap", [(0.0, r.ring_gap, L, True)] * 2),
            ("ring_uid", [(-1.0, uid, ids, False)] * 2),
            ("preview", [(-d, d, L, True)] * (2 * self.n_preview)),
            ("neighbours", nb * self.n_neighbours),
            ("curves", cb * self.n_curves),
            ("status", [flag, (0.0, uid, ids, False), (-1.0, nc, cs, False),
                        (-1.0, nc, cs, False)]),
            ("inbox", ib * self.n_inbox),
            ("implicit_f", [(-MAX_FIELD, MAX_FIELD, 1.0, True)]),
            ("implicit_grad", [(-MAX_FIELD, MAX_FIELD, 1.0, True)] * 2),
        ]
        slices, elems, start = {}, [], 0
        for name, bounds in fields:
            slices[name] = slice(start, start + len(bounds))
            start += len(bounds)
            elems += bounds
        low, high, scale, squash = (np.asarray(col) for col in zip(*elems))
        norm_scale = scale.astype(np.float32)
        norm_scale[slices["curve_distance"]] = 1.0 / NORMALIZED_DISTANCE
        object.__setattr__(self, "slices", slices)
        object.__setattr__(self, "low", _outward(low, -np.inf))
        object.__setattr__(self, "high", _outward(high, np.inf))
        object.__setattr__(self, "scale", scale.astype(np.float32))
        object.__setattr__(self, "squash", squash.astype(np.bool_))
        object.__setattr__(self, "norm_scale", norm_scale)
        object.__setattr__(self, "_squashed", np.flatnonzero(squash))

    @property
    def size(self) -> int:
        """Length D of the observation vector."""
        return int(self.low.shape[0])

    def __getitem__(self, name: str) -> slice:
        return self.slices[name]

    def space(self, obs_mode: str = "raw") -> spaces.Space:
        """The observation space of `obs_mode` (see `OBS_MODES` in `curve_env.config`)."""
        if obs_mode == "raw":
            return spaces.Box(self.low, self.high, dtype=np.float32)
        if obs_mode == "normalized":
            return spaces.Box(self.normalize(self.low), self.normalize(self.high), dtype=np.float32)
        if obs_mode == "dict":  # an OrderedDict keeps the layout's order (a dict would be sorted)
            return spaces.Dict(OrderedDict(
                (name, spaces.Box(self.low[sl], self.high[sl], dtype=np.float32))
                for name, sl in self.slices.items()))
        raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {obs_mode!r}")

    def normalize(self, obs: NDArray) -> NDArray[np.float32]:
        """(..., D) raw observations -> the normalised ones (see the class docstring), in
        [-1, 1]."""
        x = np.multiply(obs, self.norm_scale, dtype=np.float32)
        s = x[..., self._squashed]
        x[..., self._squashed] = s / (1.0 + np.abs(s))
        return x

    def element_names(self) -> list[str]:
        """(D,) a name per element: 'velocity[0]', 'neighbours[2].x', 'status.uid', ..."""
        groups = {"neighbours": NEIGHBOUR_FIELDS, "curves": CURVE_FIELDS, "inbox": INBOX_FIELDS}
        names = []
        for name, sl in self.slices.items():
            n = sl.stop - sl.start
            if name in groups:
                f = groups[name]
                names += [f"{name}[{i // len(f)}].{f[i % len(f)]}" for i in range(n)]
            elif name == "status":
                names += [f"status.{f}" for f in STATUS_FIELDS]
            else:
                names += [f"{name}[{i}]" for i in range(n)]
        return names

    def view(self, row: NDArray, obs_mode: str) -> NDArray | dict[str, NDArray]:
        """One raw (D,) observation as `obs_mode` gives it."""
        if obs_mode == "normalized":
            return self.normalize(row)
        return self.as_dict(row) if obs_mode == "dict" else row

    def as_dict(self, row: NDArray) -> dict[str, NDArray]:
        """One (D,) observation as views of its named groups (the `dict` observation)."""
        return {name: row[sl] for name, sl in self.slices.items()}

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
