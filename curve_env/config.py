"""Environment configuration: frozen dataclasses, validated before anything is built.

Every count-like setting has an upper bound (the `MAX_*` constants, each with its reason), so
a config that passes validation never asks for more memory or time than a bound allows, and
every bad value raises `ValueError` naming the parameter (also under `python -O`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

from curve_env.curves.validate import MAX_VERTICES, shown
from curve_env.rewards import RewardWeights
from curve_env.robot import RobotParams

ACTUATIONS = ("unicycle", "holonomic")
PHYSICS = ("pymunk", "disc")
"""physics backends: `curve_env.physics.World` (pymunk, the reference) and
`curve_env.disc_world.DiscWorld` (the numba disc solver, the default of batched training)"""
PROTOCOLS = ("safe", "paper")
"""admission protocols (`curve_env.comms`)"""
RENDER_MODES = (None, "human", "rgb_array")
INFO_MODES = ("full", "light", "none")
DEAD_ACTIONS = ("ignore", "raise")
OBS_MODES = ("raw", "normalized", "dict")
MAX_FILL = 0.35
"""largest fraction of the spawn area that robots (padded by SPAWN_PAD) may cover: random
placement beyond about a third of the area jams"""
SPAWN_PAD = 0.01
"""padding added to the robot radius in the fit check, and the margin between a spawned robot
and the walls [m]"""
MAX_ROBOTS = 10_000
"""upper bound of max_robots (so of n_robots and the joins): the env keeps per-slot arrays
(an observation row of up to ~1,400 float32 per slot: <= 60 MB) and the names in memory, and
spawning k robots costs O(k * n) (measured at the bound: a reset of 10^4 robots in a 16 x 13 m
arena takes 28 s and 0.4 GB, a step 0.8 s)"""
MAX_CYCLES = 10**9
"""upper bound of max_cycles: about 1.6 years of simulated time at 20 Hz, beyond any episode;
cycle * control_dt stays exact to far below a control period in float64"""
MAX_SUBSTEPS = 1000
"""upper bound of substeps: a control step costs `substeps` physics steps (measured: 20 ms
for 1000 substeps of ten robots), so a step of ten robots stays within ~20 ms"""
MAX_SUBSTEP_TRAVEL = 0.0016
"""largest distance a robot may move in one physics substep at its top speed [m]: contacts are
found only once shapes overlap, so a fresh impact penetrates up to this distance into a wall and
twice it into another robot; 1.6 mm keeps both within the physics tests' bounds (2 mm wall,
5 mm robot-robot) and far below a robot's radius (>= 5 mm) and the walls' 50 mm half thickness,
so no robot passes through a wall or another robot (the defaults move 0.4 mm, unicycle, and
1.56 mm, holonomic). Holonomic robots must also take at least one substep to change their
velocity by their top speed (max_accel * dt <= holonomic_max_speed): with a stronger drive
the robots of a jam re-accelerate to full speed every substep and overlap by up to 7 mm
(measured at max_accel = 1000 m/s^2, 16 substeps), against 2.6 mm at the limit"""
MAX_NEIGHBOURS = 64
"""upper bound of n_neighbours: 8 observation floats each, searched per robot"""
MAX_INBOX = 64
"""upper bound of n_inbox: 7 observation floats each"""
MAX_PREVIEW = 64
"""upper bound of len(preview_distances): 2 observation floats each, one curve lookup each"""
MAX_CURVES = 64
"""upper bound of max_curves: 5 observation floats each, and every robot is projected onto
every curve each step"""
MAX_CURVE_RESOLUTION = MAX_VERTICES
"""upper bound of curve_resolution [points]: the curves' own vertex cap
(`curve_env.curves.validate.MAX_VERTICES`, checked before any array is built)"""
MAX_SCHEDULE_EVENTS = 10_000
"""upper bound of len(schedule): validated as a whole at construction, O(events + names)"""
MAX_ARENA_SIDE = 1000.0
"""upper bound of each arena side [m]: float32 observations of positions keep 0.1 mm there"""
MAX_REWARD_WEIGHT = 1e6
"""upper bound of each reward weight: every term is bounded (distance <= 10, approach <= 2,
spacing <= 1, speed <= (|v| + v_d) / v_max <~ 2.5 * 10 m/s / 1e-5 m/s, collision <=
MAX_ROBOTS + 3, message <= 1; see `curve_env.rewards` and `curve_env.robot.PARAM_BOUNDS`), so
|reward| <= 1e6 * ~3e6 = 3e12: finite, also as float32 (weights are relative: 1e6 spans any
useful ratio)"""
MAX_MESSAGE_DELAY = 1000
"""upper bound of message_delay [control steps]: the bus holds every message in flight, so memory
grows with delay x messages per step; 1000 steps is 50 s at 20 Hz, beyond any protocol timeout"""
SCHEDULE_TOLERANCE = 1e-9
"""an event at time t fires at the first control step whose end time >= t - this [s]"""


@dataclass(frozen=True)
class ScheduleEvent:
    """A timed change of the robot population: remove `remove` robots, then add `add` robots.

    Semantics (checked for the whole schedule at construction, `EnvConfig.validate`):

    - Names: the n_robots robots of reset are robot_0 ... robot_{n-1}; the schedule's joiners
      take the next names in schedule order (the first event's joiners first), whatever else
      happens; `add_robots` takes names after all of the schedule's.
    - An event fires at the first control step ending at or after `t`; events of one step fire
      in schedule order. Its leavers are chosen among the robots alive before its joiners join.
    - A named removal names a robot that exists before the event (robot_0 ... of reset or a
      joiner of an earlier event), and a robot is named by at most one removal.
    - A random removal of k robots chooses among the alive robots that no removal of this or a
      later event names (`remove_robots` may not remove those either), so named removals always
      find their robot. The schedule alone must leave k such robots; if `remove_robots` took
      some, or joiners still wait (below), fewer are removed (at most the ones there are).
    - A joiner that finds no clear pose at its step (only possible when robots crowd the arena)
      joins at the first later step that has one; a named removal of it before then cancels it.
    """

    t: float
    """time of the event [s] from the start of the episode (finite, >= 0)"""
    add: int = 0
    """number of robots joining (<= MAX_ROBOTS in all)"""
    remove: int | tuple[str, ...] = 0
    """number of random robots leaving, or the names of the leavers"""


@dataclass(frozen=True)
class EnvConfig:
    """Everything that defines an episode. Build with `EnvConfig.from_kwargs(**config)`."""

    curves: tuple[Any, ...] = ("circle",)
    """curves (tasks): built-in names, file paths, spec dicts or Curve objects, in preference order"""
    n_robots: int = 6
    """robots at reset, in [0, max_robots]"""
    max_robots: int = 0
    """size of possible_agents, <= MAX_ROBOTS; 0 = n_robots plus every robot the schedule adds"""
    schedule: tuple[ScheduleEvent, ...] = ()
    """timed joins and leaves, at most MAX_SCHEDULE_EVENTS (see `ScheduleEvent`)"""
    max_cycles: int = 1200
    """control steps before truncation, in [1, MAX_CYCLES]"""
    actuation: str = "unicycle"
    """'unicycle' (v, omega) or 'holonomic' (the paper's point mass, acceleration commands)"""
    physics: str = "pymunk"
    """physics backend: 'pymunk' (`curve_env.physics.World`, the reference) or 'disc' (the numba
    rigid-disc solver, `curve_env.disc_world.DiscWorld`: the same motion without contacts, close
    to it in contact (tests/test_disc_backend.py); its physics 2-10x cheaper, the env step
    1.2-1.9x faster)"""
    render_mode: str | None = None
    """None, 'human' or 'rgb_array'"""
    infos: str = "full"
    """what each agent's info dict holds; every value a flat bool/int/float and the key set the same
    for every agent and step: 'full' = `reward_<term>` per reward term (unweighted, see
    `curve_env.rewards.TERMS`), u [m], distance [m], along_speed [m/s], target, assigned,
    robot_contacts, wall_contacts, messages_sent and left; 'light' = the `reward_<term>` keys and
    left; 'none' = empty dicts (the fastest). left is True only in the one departure row of a robot
    taken out with `remove_robots`: it did not act in that step, so its reward terms, contacts and
    messages are 0 and its u, distance, along_speed, target and assigned are those of its last step"""
    dead_actions: str = "ignore"
    """actions for agents of `possible_agents` that are not alive (departed or not yet joined):
    'ignore' them (clients that step fixed-size tensors, e.g. torchrl with use_mask=True, send an
    action for every agent of the group) or 'raise' ValueError. Unknown names always raise."""
    arena: tuple[float, float] = (2.0, 1.5)
    """arena width and height [m], each in (2 (robot radius + SPAWN_PAD), MAX_ARENA_SIDE]"""
    control_dt: float = 0.05
    """control period [s] (20 Hz), in (0, 1]"""
    substeps: int = 16
    """physics substeps per control step, in [1, MAX_SUBSTEPS], and enough that a robot at its
    top speed (robot.max_speed, unicycle; robot.holonomic_max_speed, holonomic) moves at most
    MAX_SUBSTEP_TRAVEL per substep: top speed * control_dt / substeps <= 1.6 mm; holonomic also
    robot.max_accel * control_dt / substeps <= robot.holonomic_max_speed"""
    robot: RobotParams = field(default_factory=RobotParams)
    """robot body, wheels and limits (each field bounded, `curve_env.robot.PARAM_BOUNDS`)"""
    spacing: float = 0.25
    """default desired along-curve spacing u_d [m] for curves whose spec gives none; at least
    two robot radii (checked with each curve's own spacing, `curve_env.tasks`)"""
    desired_speed: float = 0.08
    """desired along-curve speed v_d [m/s] (times each curve's speed profile), <= robot.max_speed"""
    comm_radius: float = 0.5
    """communication radius [m] (the paper's assumption 4 needs >= u_d)"""
    sensing_radius: float = 0.5
    """radius within which neighbours are observed [m]"""
    n_neighbours: int = 6
    """neighbour slots in the observation, in [1, MAX_NEIGHBOURS]"""
    preview_distances: tuple[float, ...] = (0.02, 0.05, 0.1, 0.2)
    """arc lengths ahead of u* of the preview points [m], 1 to MAX_PREVIEW of them"""
    n_inbox: int = 4
    """message slots in the observation, in [1, MAX_INBOX]"""
    obs_mode: str = "raw"
    """'raw' (SI units, the reference controller's input), 'normalized' (every element in
    [-1, 1], `curve_env.spaces.ObsLayout.normalize`) or 'dict' (the raw row's named groups)"""
    max_curves: int = 4
    """curve slots in the observation (>= number of curves), in [1, MAX_CURVES]"""
    curve_resolution: int = 0
    """resample every curve to this many points (the paper uses 400), in [16,
    MAX_CURVE_RESOLUTION]; 0 keeps the native one"""
    claim_tolerance: float = 0.05
    """how close to its target curve a robot must be to claim a place [m]"""
    protocol: str = "safe"
    """admission exchanges the message bus vouches for: 'safe' (the default: a ring token that
    grants only on an exact count -- a loop, or a one-leg count that ends at the robot across
    the one gap the radio does not bridge -- `docs/admission.md`: never above N and no false
    refusal without the referee, by an argument under stated assumptions; a curve fills from
    empty 6-11 times slower than with 'paper', and a ring with two or more gaps out of reach is
    never counted) or 'paper' (Algorithms 1 and 2 as printed: fast, but they over-grant without
    the referee and can refuse a curve with room); the reference policy follows it"""
    referee: bool = True
    """the bus never lets a curve hold more than N robots (overrides counted); False: the protocol alone"""
    message_loss: float = 0.0
    """probability that a radio message is lost (from the env's seeded generator)"""
    message_delay: int = 0
    """control steps a radio message spends in flight beyond the next observation, in [0,
    MAX_MESSAGE_DELAY]"""
    reward: RewardWeights = field(default_factory=RewardWeights)
    """reward term weights by name (`curve_env.rewards`: the registered terms)"""
    task: type | None = None
    """the scenario: a `curve_env.scenario.CurveTask` subclass (None: `CurveTask`, the paper's task),
    which owns spawning, the curves, the observation layout, the rewards and the referee"""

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
            kw["schedule"] = _schedule_tuple(kw["schedule"])
        if isinstance(kw.get("robot"), dict):
            kw["robot"] = _dataclass_from_dict(RobotParams, kw["robot"], "robot")
        if isinstance(kw.get("reward"), dict):
            names = sorted(map(repr, (k for k in kw["reward"] if not isinstance(k, str))))
            if names:
                raise ValueError(f"reward has key(s) that are not term names: {', '.join(names)}")
            kw["reward"] = RewardWeights(**kw["reward"])
        for key in ("arena", "preview_distances"):
            if key in kw:
                kw[key] = _float_tuple(key, kw[key])
        cfg = cls(**kw)
        cfg.validate()
        if cfg.max_robots == 0:
            cfg = replace(cfg, max_robots=cfg.n_robots + sum(e.add for e in cfg.schedule))
        return cfg

    def validate(self) -> None:
        """Raise ValueError naming the first bad parameter."""
        _int("n_robots", self.n_robots, 0, MAX_ROBOTS)
        _int("max_robots", self.max_robots, 0, MAX_ROBOTS)
        _int("max_cycles", self.max_cycles, 1, MAX_CYCLES)
        _int("substeps", self.substeps, 1, MAX_SUBSTEPS)
        _int("n_neighbours", self.n_neighbours, 1, MAX_NEIGHBOURS)
        _int("n_inbox", self.n_inbox, 1, MAX_INBOX)
        _int("max_curves", self.max_curves, 1, MAX_CURVES)
        _int("curve_resolution", self.curve_resolution, 0, MAX_CURVE_RESOLUTION)
        if 0 < self.curve_resolution < 16:
            raise ValueError(f"curve_resolution must be 0 or >= 16 points, got {self.curve_resolution}")
        if self.actuation not in ACTUATIONS:
            raise ValueError(f"actuation must be one of {ACTUATIONS}, got {self.actuation!r}")
        if self.physics not in PHYSICS:
            raise ValueError(f"physics must be one of {PHYSICS}, got {shown(self.physics)}")
        if self.obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {OBS_MODES}, got {self.obs_mode!r}")
        if self.render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES}, got {self.render_mode!r}")
        if self.infos not in INFO_MODES:
            raise ValueError(f"infos must be one of {INFO_MODES}, got {self.infos!r}")
        if self.dead_actions not in DEAD_ACTIONS:
            raise ValueError(f"dead_actions must be one of {DEAD_ACTIONS}, got {self.dead_actions!r}")
        if not isinstance(self.robot, RobotParams):
            raise ValueError(f"robot must be a RobotParams or a dict, got {type(self.robot).__name__}")
        if not isinstance(self.reward, RewardWeights):
            raise ValueError(f"reward must be a RewardWeights or a dict, got {type(self.reward).__name__}")
        arena = _float_tuple("arena", self.arena)
        if len(arena) != 2:
            raise ValueError(f"arena must be (width, height) in m, got {self.arena!r}")
        for i, side in enumerate(arena):
            _positive(f"arena[{i}]", side, upper=MAX_ARENA_SIDE)
        margin = 2.0 * (self.robot.radius + SPAWN_PAD)
        if min(arena) <= margin:
            raise ValueError(f"arena {self.arena!r} m leaves no room to place a robot of radius "
                             f"{self.robot.radius} m: each side must exceed {margin:.3f} m")
        _positive("control_dt", self.control_dt, upper=1.0)
        self._check_substep_travel()
        _positive("spacing", self.spacing)  # its floor, 2 robot radii: curve_env.tasks
        _positive("desired_speed", self.desired_speed)
        if self.desired_speed > self.robot.max_speed:
            raise ValueError(
                f"desired_speed {self.desired_speed} m/s exceeds the robot's top speed "
                f"{self.robot.max_speed:.4f} m/s"
            )
        _positive("comm_radius", self.comm_radius)
        _positive("sensing_radius", self.sensing_radius)
        _positive("claim_tolerance", self.claim_tolerance)
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"protocol must be one of {PROTOCOLS}, got {self.protocol!r}")
        if not isinstance(self.referee, bool):
            raise ValueError(f"referee must be True or False, got {self.referee!r}")
        if not _finite(self.message_loss) or not 0.0 <= self.message_loss < 1.0:
            raise ValueError(f"message_loss must be a probability in [0, 1), got {self.message_loss!r}")
        _int("message_delay", self.message_delay, 0, MAX_MESSAGE_DELAY)
        preview = _float_tuple("preview_distances", self.preview_distances)
        if not preview:
            raise ValueError("preview_distances must hold at least one arc length [m]")
        if len(preview) > MAX_PREVIEW:
            raise ValueError(f"preview_distances holds {len(preview)} arc lengths, at most "
                             f"{MAX_PREVIEW} allowed")
        for i, d in enumerate(preview):
            _positive(f"preview_distances[{i}]", d)
        for name, w in self.reward.items():
            if not _finite(w) or not 0 <= w <= MAX_REWARD_WEIGHT:
                raise ValueError(f"reward.{name} must be a finite weight in [0, "
                                 f"{MAX_REWARD_WEIGHT:g}], got {shown(w)}")
        if self.task is not None:
            from curve_env.scenario import CurveTask

            if not (isinstance(self.task, type) and issubclass(self.task, CurveTask)):
                raise ValueError(f"task must be None or a subclass of curve_env.scenario.CurveTask, "
                                 f"got {shown(self.task)}")
        if not isinstance(self.curves, tuple) or not self.curves:
            raise ValueError("curves must name at least one curve")
        if len(self.curves) > self.max_curves:
            raise ValueError(f"{len(self.curves)} curves exceed max_curves={self.max_curves}")
        self._check_schedule()

    def _check_substep_travel(self) -> None:
        """substeps must be enough that no robot moves more than MAX_SUBSTEP_TRAVEL per
        physics substep (see its docstring)."""
        holonomic = self.actuation == "holonomic"
        top = self.robot.holonomic_max_speed if holonomic else self.robot.max_speed
        travel = top * self.control_dt / self.substeps
        if travel > MAX_SUBSTEP_TRAVEL:
            need = math.ceil(top * self.control_dt / MAX_SUBSTEP_TRAVEL)
            which = "robot.holonomic_max_speed" if holonomic else "robot.max_speed"
            raise ValueError(
                f"substeps={self.substeps} is too few: at its top speed ({which} = {top:.4g} "
                f"m/s) a robot moves {travel * 1e3:.3g} mm per physics substep (control_dt "
                f"{self.control_dt} s / substeps), more than {MAX_SUBSTEP_TRAVEL * 1e3:g} mm, "
                f"and could pass through walls or robots; use substeps >= {need}, a shorter "
                f"control_dt or a lower top speed"
            )
        dv = self.robot.max_accel * self.control_dt / self.substeps
        if holonomic and dv > top:
            need = math.ceil(self.robot.max_accel * self.control_dt / top)
            raise ValueError(
                f"substeps={self.substeps} is too few for robot.max_accel = "
                f"{self.robot.max_accel:.4g} m/s^2: a holonomic robot's velocity could change by "
                f"{dv:.3g} m/s in one physics substep, more than its top speed "
                f"robot.holonomic_max_speed = {top:.4g} m/s (jams then overlap beyond the "
                f"physics bounds); use substeps >= {need}, a shorter control_dt or a lower "
                f"max_accel"
            )

    def _check_schedule(self) -> None:
        """The schedule as a whole (see `ScheduleEvent`): times in order, names that exist and
        are removed once, counts that the population supports, and every population fits."""
        if not isinstance(self.schedule, tuple):
            raise ValueError(f"schedule must be a list of events, got {self.schedule!r}")
        if len(self.schedule) > MAX_SCHEDULE_EVENTS:
            raise ValueError(f"schedule holds {len(self.schedule)} events, at most "
                             f"{MAX_SCHEDULE_EVENTS} allowed")
        for i, e in enumerate(self.schedule):
            _check_event(e, i)
        last = -math.inf
        for i, e in enumerate(self.schedule):
            if e.t < last:
                raise ValueError(f"schedule[{i}].t={e.t} s is earlier than the event before it")
            last = e.t
        joins = sum(e.add for e in self.schedule)
        total = self.n_robots + joins
        if total > MAX_ROBOTS:
            raise ValueError(f"n_robots={self.n_robots} plus the schedule's {joins} joins make "
                             f"{total} robots, more than MAX_ROBOTS={MAX_ROBOTS}")
        if self.max_robots and self.max_robots < total:
            raise ValueError(
                f"max_robots={self.max_robots} is below n_robots={self.n_robots} plus the "
                f"schedule's {joins} joins ({total})"
            )
        n_names = self.max_robots or total
        named_at: dict[int, int] = {}  # slot -> index of the event that removes it by name
        for i, e in enumerate(self.schedule):
            for name in e.remove if isinstance(e.remove, tuple) else ():
                slot = _slot_of_name(name, n_names)
                if slot is None:
                    raise ValueError(f"schedule[{i}].remove names {name!r}, which is not one of "
                                     f"robot_0 ... robot_{n_names - 1} (possible_agents)")
                if slot in named_at:
                    raise ValueError(f"schedule[{i}].remove names {name!r}, which "
                                     f"schedule[{named_at[slot]}] already removes")
                named_at[slot] = i
        self._check_fit(self.n_robots, "n_robots")
        alive = self.n_robots  # robots alive before the event
        reserved = sum(1 for s in named_at if s < self.n_robots)  # alive, named by a later event
        joined = self.n_robots  # names given so far
        step, present = 0, alive  # the current control step and the robots in it (joins first)
        for i, e in enumerate(self.schedule):
            fires = self.fire_step(e.t)
            if fires is None:
                break  # this event and the later ones never fire
            if fires != step:
                step, present = fires, alive
            named = e.remove if isinstance(e.remove, tuple) else ()
            for name in named:
                if _slot_of_name(name, n_names) >= joined:
                    raise ValueError(
                        f"schedule[{i}].remove names {name!r}, which has not joined by "
                        f"t={e.t} s (the names given by then are robot_0 ... robot_{joined - 1})")
            k = 0 if isinstance(e.remove, tuple) else e.remove
            free = alive - reserved
            if k > free:
                raise ValueError(
                    f"schedule[{i}].remove={k} at t={e.t} s exceeds the {free} robots that can "
                    f"leave then ({alive} alive, {reserved} of them named by this or a later "
                    f"removal)")
            alive += e.add - len(named) - k
            reserved += sum(1 for s in range(joined, joined + e.add) if s in named_at)
            reserved -= len(named)
            joined += e.add
            present += e.add  # this step's leavers are still in the arena when joiners come
            self._check_fit(present, f"schedule[{i}] (t={e.t} s)")

    def _check_fit(self, n: int, source: str) -> None:
        """Raise if `n` robots at once exceed `fit_capacity`, naming `source`, the parameter
        that brings them."""
        fit = self.fit_capacity()
        if n > fit:
            raise ValueError(
                f"{source} brings {n} robots into the arena at once; they do not fit: at most "
                f"{fit} robots of radius {self.robot.radius} m fit in the {self.arena[0]} x "
                f"{self.arena[1]} m arena (padded by SPAWN_PAD they may cover {MAX_FILL:.0%} of "
                f"the spawn area)"
            )

    def fit_capacity(self) -> int:
        """Most robots that may be in the arena at once: padded by SPAWN_PAD they cover at most
        MAX_FILL of the spawn area (the arena less a margin of radius + SPAWN_PAD)."""
        w, h = self.arena
        pad = self.robot.radius + SPAWN_PAD
        return math.floor(MAX_FILL * (w - 2.0 * pad) * (h - 2.0 * pad) / (math.pi * pad**2))

    def fire_step(self, t: float) -> int | None:
        """The control step (1, 2, ...) at which an event at time `t` [s] fires: the first one
        ending at or after t - SCHEDULE_TOLERANCE; None if that is after max_cycles."""
        if t > self.max_cycles * self.control_dt + SCHEDULE_TOLERANCE:
            return None
        return max(1, math.ceil((t - SCHEDULE_TOLERANCE) / self.control_dt))


def _finite(x: Any) -> bool:
    """x is a real number (not a bool) that is finite; ints of any size compare exactly."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return False
    return isinstance(x, int) or math.isfinite(x)


def _int(name: str, value: Any, low: int, high: int) -> None:
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {shown(value)}")


def _positive(name: str, value: Any, upper: float = math.inf) -> None:
    """value is a finite number in (0, upper], and at most 1e300 (a margin below the float64
    limit, so that sums and differences with other lengths and speeds stay finite)."""
    if not _finite(value) or not 0.0 < value <= upper:
        bound = "" if upper == math.inf else f" and <= {upper:g}"
        raise ValueError(f"{name} must be a finite number > 0{bound}, got {shown(value)}")
    if value > 1e300:
        raise ValueError(f"{name} must be a finite number > 0 and <= 1e300, got {shown(value)}")


def _float_tuple(name: str, value: Any) -> tuple:
    if isinstance(value, (list, tuple)):
        return tuple(value)
    raise ValueError(f"{name} must be a list or tuple of numbers, got {shown(value)}")


def _as_curve_tuple(curves: Any) -> tuple[Any, ...]:
    if isinstance(curves, (list, tuple)):
        return tuple(curves)
    return (curves,)


def _schedule_tuple(schedule: Any) -> tuple[ScheduleEvent, ...]:
    if schedule is None:
        return ()
    if not isinstance(schedule, (list, tuple)):
        raise ValueError(f"schedule must be a list of events like {{'t': 5.0, 'add': 2}}, "
                         f"got {shown(schedule)}")
    if len(schedule) > MAX_SCHEDULE_EVENTS:
        raise ValueError(f"schedule holds {len(schedule)} events, at most "
                         f"{MAX_SCHEDULE_EVENTS} allowed")
    return tuple(_event(e, i) for i, e in enumerate(schedule))


def _slot_of_name(name: str, n_names: int) -> int | None:
    """The slot of agent `name` ('robot_<i>', 0 <= i < n_names), None if it is none."""
    digits = name[len("robot_"):]
    if (not name.startswith("robot_") or not digits.isdigit() or not digits.isascii()
            or len(digits) > 6 or str(int(digits)) != digits or int(digits) >= n_names):
        return None
    return int(digits)


def _event(e: Any, i: int) -> ScheduleEvent:
    if isinstance(e, ScheduleEvent):
        ev = e
    elif isinstance(e, dict):
        unknown = sorted(set(e) - {"t", "add", "remove"}, key=str)
        if unknown:
            raise ValueError(f"schedule[{i}] has unknown key(s) {unknown}; allowed: t, add, remove")
        if "t" not in e:
            raise ValueError(f"schedule[{i}] needs a time 't' in s")
        remove = e.get("remove", 0)
        if isinstance(remove, list):
            remove = tuple(remove)
        ev = ScheduleEvent(t=e["t"], add=e.get("add", 0), remove=remove)
    else:
        raise ValueError(f"schedule[{i}] must be a dict like {{'t': 5.0, 'add': 2}}, got "
                         f"{shown(e)}")
    _check_event(ev, i)
    return ev


def _check_event(ev: Any, i: int) -> None:
    if not isinstance(ev, ScheduleEvent):
        raise ValueError(f"schedule[{i}] must be a ScheduleEvent or a dict, got {ev!r}")
    if not _finite(ev.t) or ev.t < 0 or ev.t > 1e300:
        raise ValueError(f"schedule[{i}].t must be a finite time in [0, 1e300] s, got "
                         f"{shown(ev.t)}")
    _int(f"schedule[{i}].add", ev.add, 0, MAX_ROBOTS)
    if isinstance(ev.remove, tuple):
        if not all(isinstance(n, str) for n in ev.remove):
            raise ValueError(f"schedule[{i}].remove must be a count or a list of agent names")
        if len(ev.remove) > MAX_ROBOTS:
            raise ValueError(f"schedule[{i}].remove names {len(ev.remove)} robots, more than "
                             f"MAX_ROBOTS={MAX_ROBOTS}")
    else:
        _int(f"schedule[{i}].remove", ev.remove, 0, MAX_ROBOTS)


def _dataclass_from_dict(cls: type, values: dict, name: str) -> Any:
    allowed = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - allowed, key=str)
    if unknown:
        raise ValueError(f"{name} has unknown key(s) {unknown}; allowed: {sorted(allowed)}")
    return cls(**values)
