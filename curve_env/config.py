"""Environment configuration: frozen dataclasses, validated before anything is built."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

from curve_env.curves.validate import MAX_VERTICES
from curve_env.robot import RobotParams

ACTUATIONS = ("unicycle", "holonomic")
RENDER_MODES = (None, "human", "rgb_array")
MAX_FILL = 0.35
"""largest fraction of the arena that robots (padded by SPAWN_PAD) may cover: random placement
beyond about a third of the area jams"""
SPAWN_PAD = 0.01
"""padding added to the robot radius in the fit check [m]"""


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the named reward terms (each term is <= 0; total = sum of weight * term)."""

    distance: float = 1.0
    """|distance to the assigned curve| / spacing scale, for admitted robots"""
    approach: float = 0.2
    """|distance to the target curve| [m], for robots not (yet) admitted"""
    spacing: float = 1.0
    """shortfall of the smaller ring gap below u_d, over u_d, for admitted robots"""
    speed: float = 0.5
    """|along-curve speed - desired speed| / v_max, for admitted robots"""
    collision: float = 1.0
    """robot-robot and wall contacts during the step"""
    message: float = 0.01
    """messages sent during the step"""


@dataclass(frozen=True)
class ScheduleEvent:
    """A timed change of the robot population: add `add` robots or remove `remove` robots."""

    t: float
    """time of the event [s] from the start of the episode"""
    add: int = 0
    """number of robots joining"""
    remove: int | tuple[str, ...] = 0
    """number of random robots leaving, or the names of the leavers"""


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines an episode. Build with `EnvConfig.from_kwargs(**config)`."""

    curves: tuple[Any, ...] = ("circle",)
    """curves (tasks): built-in names, file paths, spec dicts or Curve objects, in preference order"""
    n_robots: int = 6
    """robots at reset"""
    max_robots: int = 0
    """size of possible_agents; 0 = n_robots plus every robot the schedule adds"""
    schedule: tuple[ScheduleEvent, ...] = ()
    """timed joins and leaves"""
    max_cycles: int = 1200
    """control steps before truncation"""
    actuation: str = "unicycle"
    """'unicycle' (v, omega) or 'holonomic' (the paper's point mass, acceleration commands)"""
    render_mode: str | None = None
    """None, 'human' or 'rgb_array'"""
    arena: tuple[float, float] = (2.0, 1.5)
    """arena width and height [m]"""
    control_dt: float = 0.05
    """control period [s] (20 Hz)"""
    substeps: int = 16
    """physics substeps per control step"""
    robot: RobotParams = field(default_factory=RobotParams)
    """robot body, wheels and limits"""
    spacing: float = 0.25
    """default desired along-curve spacing u_d [m] for curves whose spec gives none"""
    desired_speed: float = 0.08
    """desired along-curve speed v_d [m/s] (times each curve's speed profile)"""
    comm_radius: float = 0.5
    """communication radius [m] (the paper's assumption 4 needs >= u_d)"""
    sensing_radius: float = 0.5
    """radius within which neighbours are observed [m]"""
    n_neighbours: int = 6
    """neighbour slots in the observation"""
    preview_distances: tuple[float, ...] = (0.02, 0.05, 0.1, 0.2)
    """arc lengths ahead of u* of the preview points [m]"""
    n_inbox: int = 4
    """message slots in the observation"""
    max_curves: int = 4
    """curve slots in the observation (>= number of curves)"""
    curve_resolution: int = 0
    """resample every curve to this many points (the paper uses 400); 0 keeps the native one"""
    claim_tolerance: float = 0.05
    """how close to its target curve a robot must be to claim a place [m]"""
    reward: RewardWeights = field(default_factory=RewardWeights)
    """reward term weights"""

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> EnvConfig:
        """Build a validated config; unknown keys raise ValueError."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - names)
        if unknown:
            raise ValueError(f"unknown config key(s) {unknown}; allowed: {sorted(names)}")
        kw = dict(kwargs)
        if "curves" in kw:
            kw["curves"] = _as_curve_tuple(kw["curves"])
        if "schedule" in kw:
            kw["schedule"] = tuple(_event(e, i) for i, e in enumerate(kw["schedule"] or ()))
        if isinstance(kw.get("robot"), dict):
            kw["robot"] = _dataclass_from_dict(RobotParams, kw["robot"], "robot")
        if isinstance(kw.get("reward"), dict):
            kw["reward"] = _dataclass_from_dict(RewardWeights, kw["reward"], "reward")
        for key in ("arena", "preview_distances"):
            if key in kw and isinstance(kw[key], list):
                kw[key] = tuple(kw[key])
        cfg = cls(**kw)
        cfg.validate()
        if cfg.max_robots == 0:
            cfg = replace(cfg, max_robots=cfg.n_robots + sum(e.add for e in cfg.schedule))
        return cfg

    def validate(self) -> None:
        """Raise ValueError naming the first bad parameter."""
        _int("n_robots", self.n_robots, 0)
        _int("max_robots", self.max_robots, 0)
        _int("max_cycles", self.max_cycles, 1)
        _int("substeps", self.substeps, 1)
        _int("n_neighbours", self.n_neighbours, 1)
        _int("n_inbox", self.n_inbox, 1)
        _int("max_curves", self.max_curves, 1)
        _int("curve_resolution", self.curve_resolution, 0)
        if 0 < self.curve_resolution < 16 or self.curve_resolution > MAX_VERTICES:
            raise ValueError(
                f"curve_resolution must be 0 or in [16, {MAX_VERTICES}] points, "
                f"got {self.curve_resolution}"
            )
        if self.actuation not in ACTUATIONS:
            raise ValueError(f"actuation must be one of {ACTUATIONS}, got {self.actuation!r}")
        if self.render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES}, got {self.render_mode!r}")
        if not isinstance(self.robot, RobotParams):
            raise ValueError(f"robot must be a RobotParams or a dict, got {type(self.robot).__name__}")
        if not isinstance(self.reward, RewardWeights):
            raise ValueError(f"reward must be a RewardWeights or a dict, got {type(self.reward).__name__}")
        if len(self.arena) != 2:
            raise ValueError(f"arena must be (width, height) in m, got {self.arena!r}")
        for i, side in enumerate(self.arena):
            _positive(f"arena[{i}]", side)
        _positive("control_dt", self.control_dt, upper=1.0)
        _positive("spacing", self.spacing)
        _positive("desired_speed", self.desired_speed)
        if self.desired_speed > self.robot.max_speed:
            raise ValueError(
                f"desired_speed {self.desired_speed} m/s exceeds the robot's top speed "
                f"{self.robot.max_speed:.4f} m/s"
            )
        _positive("comm_radius", self.comm_radius)
        _positive("sensing_radius", self.sensing_radius)
        _positive("claim_tolerance", self.claim_tolerance)
        if not self.preview_distances:
            raise ValueError("preview_distances must hold at least one arc length [m]")
        for i, d in enumerate(self.preview_distances):
            _positive(f"preview_distances[{i}]", d)
        for f in fields(self.reward):
            w = getattr(self.reward, f.name)
            if not _is_real(w) or not math.isfinite(w) or w < 0:
                raise ValueError(f"reward.{f.name} must be a finite weight >= 0, got {w!r}")
        if not self.curves:
            raise ValueError("curves must name at least one curve")
        if len(self.curves) > self.max_curves:
            raise ValueError(f"{len(self.curves)} curves exceed max_curves={self.max_curves}")
        total = self.n_robots + sum(e.add for e in self.schedule)
        if self.max_robots and self.max_robots < total:
            raise ValueError(
                f"max_robots={self.max_robots} is below n_robots plus scheduled joins ({total})"
            )
        free = self.arena[0] * self.arena[1]
        disc = math.pi * (self.robot.radius + SPAWN_PAD) ** 2
        peak = self.peak_robots()
        if peak * disc > MAX_FILL * free:
            raise ValueError(
                f"{peak} robots of radius {self.robot.radius} m do not fit in the "
                f"{self.arena[0]} x {self.arena[1]} m arena"
            )
        last = -math.inf
        for i, e in enumerate(self.schedule):
            if e.t < last:
                raise ValueError(f"schedule[{i}].t={e.t} s is earlier than the event before it")
            last = e.t


    def peak_robots(self) -> int:
        """Most robots alive at once over the schedule (joins counted before leaves)."""
        alive = peak = self.n_robots
        for e in self.schedule:
            alive += e.add
            peak = max(peak, alive)
            alive -= min(alive, len(e.remove) if isinstance(e.remove, tuple) else e.remove)
        return peak


def _is_real(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _int(name: str, value: Any, low: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


def _positive(name: str, value: Any, upper: float = math.inf) -> None:
    if not _is_real(value) or not math.isfinite(value) or not 0.0 < value <= upper:
        bound = "" if upper == math.inf else f" and <= {upper}"
        raise ValueError(f"{name} must be a finite number > 0{bound}, got {value!r}")


def _as_curve_tuple(curves: Any) -> tuple[Any, ...]:
    if isinstance(curves, (list, tuple)):
        return tuple(curves)
    return (curves,)


def _event(e: Any, i: int) -> ScheduleEvent:
    if isinstance(e, ScheduleEvent):
        ev = e
    elif isinstance(e, dict):
        unknown = sorted(set(e) - {"t", "add", "remove"})
        if unknown:
            raise ValueError(f"schedule[{i}] has unknown key(s) {unknown}; allowed: t, add, remove")
        if "t" not in e:
            raise ValueError(f"schedule[{i}] needs a time 't' in s")
        remove = e.get("remove", 0)
        if isinstance(remove, list):
            remove = tuple(remove)
        ev = ScheduleEvent(t=e["t"], add=e.get("add", 0), remove=remove)
    else:
        raise ValueError(f"schedule[{i}] must be a dict like {{'t': 5.0, 'add': 2}}, got {e!r}")
    if not _is_real(ev.t) or not math.isfinite(ev.t) or ev.t < 0:
        raise ValueError(f"schedule[{i}].t must be a finite time >= 0 s, got {ev.t!r}")
    _int(f"schedule[{i}].add", ev.add, 0)
    if isinstance(ev.remove, tuple):
        if not all(isinstance(n, str) for n in ev.remove):
            raise ValueError(f"schedule[{i}].remove must be a count or a list of agent names")
    else:
        _int(f"schedule[{i}].remove", ev.remove, 0)
    return ev


def _dataclass_from_dict(cls: type, values: dict, name: str) -> Any:
    allowed = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - allowed)
    if unknown:
        raise ValueError(f"{name} has unknown key(s) {unknown}; allowed: {sorted(allowed)}")
    return cls(**values)
