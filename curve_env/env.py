"""The closed-curve tracking environment: a PettingZoo ParallelEnv.

Description
-----------
n e-puck-sized disc robots in a walled 2.0 m x 1.5 m arena (pymunk physics, or the numba disc
solver with `physics="disc"`: see Physics below) must reach one of the closed curves (tasks),
move along it at a desired speed, keep an along-curve spacing of at least u_d and never collide. A curve of length L takes N = L / u_d robots (u_d is adjusted so N
is whole). Robots choose a curve through admission messages (the paper's Algorithms 1 and 2),
which are part of their actions. Robots may join and leave during an episode.

Action Space
------------
`Box(-1, 1, (9,), float32)` per robot; see `curve_env.spaces` for the table and
`CurveTrackingEnv.encode_action` / `decode_action`. Unicycle: (v / v_max, omega / omega_max),
scaled so neither wheel exceeds its limit. Holonomic: (ax, ay) / a_max. Values outside [-1, 1]
are clipped; NaN, inf and wrong shapes raise ValueError naming the agent. `step` needs an action
for every alive agent; actions for agents of `possible_agents` that are not alive are ignored
(`dead_actions="raise"` makes them an error), unknown names raise ValueError.

Observation Space
-----------------
`Box(D,)` float32 with the bounds this config's values can reach (`ObsLayout.for_config`:
the arena-and-curves diagonal for distances, 1 / the smallest curvature radius, the longest
curve for ring gaps, the sensing radius for neighbours, 3 x the robot's limits for speeds);
the index table is in `curve_env.spaces` (`env.layout` gives named slices). Everything is
local to the robot: its own motion, its target curve near it, ring gaps to its neighbours on
that curve, robots within its sensing radius, its inbox. `obs_mode="normalized"` gives the
same row with every element in [-1, 1] (`ObsLayout.normalize`; the settled curve distance of
0.3 mm reads 0.2-0.3), `obs_mode="dict"` a `Dict` of the raw row's named groups (views).

Rewards
-------
Named terms times `reward` weights (`curve_env.rewards`), each reported per robot as the flat
info key `reward_<term>` (`env.reward_terms`): distance to the assigned curve, approach (robots
not admitted), spacing below u_d, speed error along the curve, collisions and messages, and any
term registered with `curve_env.rewards.term` (one function, its weight looked up by name).

Infos
-----
Flat numbers only, the same keys for every agent and step (so tensor-based clients such as
torchrl can stack them): `env.info_keys` (`INFO_KEYS` with `infos="full"`, `LIGHT_INFO_KEYS`
with "light" for the built-in terms, none with "none"; `curve_env.config.EnvConfig.infos` says
what each key holds).

Episode End
-----------
Truncation after `max_cycles` control steps; afterwards `step`, `add_robots` and
`remove_robots` raise `ValueError` until `reset`. A robot that leaves (schedule or
`remove_robots`) appears once with termination True. Joiners get fresh names from
`possible_agents`; names are never reused within an episode: the schedule's joiners take the
names after the first n_robots in schedule order, `add_robots` the ones after those (see
`curve_env.config.ScheduleEvent` for the schedule's semantics).

Before the first `reset` the read-only properties are well-defined empty values:
`message_counters` all zero, `admission_attempts` and `assigned` empty, `state()` zeros,
`snapshot()` no robots, `record` None.

Physics
-------
| `physics` | backend | contacts |
|---|---|---|
| "pymunk" (default) | `curve_env.physics.World`: pymunk, the reference | pymunk's solver (joints and contacts together, 0.5 mm slop) |
| "disc" | `curve_env.disc_world.DiscWorld`: the numba disc solver `curve_env.disc` | position projection and speculative velocity contacts; within 0.5 mm of pymunk's over 3 s of contact (1.35 mm for a unicycle robot turning into a wall) |

Both carry the whole task (admission messages, schedules, joins and leaves, several curves,
unicycle and holonomic) through the same interface; without contacts they move the robots
identically (to within 1e-9 m).

Arguments
---------
See `curve_env.config.EnvConfig` (each field documented with units); unknown keys raise.

Version History
---------------
- v0: initial release.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium
import numpy as np
from gymnasium.utils import EzPickle, seeding
from numpy.typing import NDArray
from pettingzoo import ParallelEnv

from curve_env import rewards
from curve_env.comms import Counters, MessageBus
from curve_env.config import EnvConfig, shown
from curve_env.curves import Curve
from curve_env.physics import LiveState, World
from curve_env.pipeline import Measured, Observed, Pipeline
from curve_env.scenario import CurveTask
from curve_env.schedule import NO_SLOTS, SchedulePlan, ScheduleRun
from curve_env.spaces import ACTION_DIM, ActionCodec, DecodedActions, Message, action_space
from curve_env.worlds import add_robots, make_world

STATE_FIELDS = 8
"""per slot in `state()`: alive, x, y, cos heading, sin heading, vx, vy, assigned curve"""
REWARD_INFO_KEYS = tuple(f"reward_{t}" for t in rewards.TERMS)
"""info keys of the built-in unweighted reward terms, in `rewards.TERMS` order (an env's own,
with the terms its config weighs, are `env.info_keys`)"""
TRACKING_INFO_KEYS = ("u", "distance", "along_speed", "target", "assigned", "robot_contacts",
                      "wall_contacts", "messages_sent")
"""info keys beyond the reward terms with `infos="full"` (`EnvConfig.infos` gives their units)"""
INFO_KEYS = (*REWARD_INFO_KEYS, *TRACKING_INFO_KEYS, "left")
"""every agent's info keys with `infos="full"` and the built-in reward terms"""
LIGHT_INFO_KEYS = (*REWARD_INFO_KEYS, "left")
"""every agent's info keys with `infos="light"` and the built-in reward terms"""


def info_keys(terms: tuple[str, ...], infos: str) -> tuple[str, ...]:
    """Every agent's info keys for reward `terms` and an `infos` mode ("full", "light", "none")."""
    if infos == "none":
        return ()
    reward_keys = tuple(f"reward_{t}" for t in terms)
    return (*reward_keys, *TRACKING_INFO_KEYS, "left") if infos == "full" else (*reward_keys, "left")


def info_builder(keys: tuple[str, ...], fixed: dict | None = None):
    """A function of agent names (n,) and one column of n values per key of `keys` not in
    `fixed` returning {name: info dict {key: its column's value, or `fixed`'s}}.

    Its body is one dict comprehension over the zipped columns whose inner dict is a dict
    display with `keys` as constants, which CPython builds presized in one instruction: about
    half the time of `dict(zip(keys, values))` for the 16 keys of `infos="full"`, with no call
    and no row tuple per agent."""
    fixed = fixed or {}
    cols = [k for k in keys if k not in fixed]
    args = ", ".join(f"v{i}" for i in range(len(cols)))
    value = {k: f"v{i}" for i, k in enumerate(cols)} | {k: repr(v) for k, v in fixed.items()}
    items = ", ".join(f"{k!r}: {value[k]}" for k in keys)
    scope: dict = {}
    exec(f"def info_dicts(names, {args}):\n"  # noqa: S102 (keys are str, fixed values reprs)
         f"    return {{a: {{{items}}} for a, {args} in zip(names, {args})}}\n", scope)
    return scope["info_dicts"]


def check_seed(seed) -> int | None:
    """`seed` as an int (or None); ValueError unless None or an integer >= 0."""
    if seed is None:
        return None
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be None or an integer >= 0, got {shown(seed)}")
    return int(seed)


def check_comm_radius(cfg: EnvConfig, spacings: NDArray[np.float64]) -> None:
    """The paper's assumption 4: `cfg.comm_radius` [m] at least every curve's spacing u_d [m]."""
    if cfg.comm_radius < spacings.max():
        raise ValueError(
            f"comm_radius {cfg.comm_radius} m is below the spacing u_d "
            f"{spacings.max():.3f} m (the paper's assumption 4 needs comm_radius >= u_d)"
        )


@dataclass(frozen=True)
class StepRecord:
    """Arrays describing the last step, rows = robots alive during it (for metrics and render)."""

    time: float  # [s]
    slots: NDArray[np.int64]  # (n,)
    position: NDArray  # (n, 2) [m]
    heading: NDArray  # (n,) [rad]
    velocity: NDArray  # (n, 2) [m/s]
    target: NDArray[np.int64]  # (n,)
    assigned: NDArray[np.int64]  # (n,)
    u: NDArray  # (n,) arc length on the target curve [m]
    distance: NDArray  # (n,) signed distance to the target curve [m]
    along_speed: NDArray  # (n,) [m/s]
    desired_speed: NDArray  # (n,) [m/s]
    ring_gap: NDArray  # (n, 2) [m]
    has_ring: NDArray[np.bool_]  # (n,)
    robot_contacts: NDArray[np.int64]  # (n,)
    wall_contacts: NDArray[np.int64]  # (n,)
    reward: NDArray  # (n,)
    terms: dict[str, NDArray]
    links: NDArray[np.int64]  # (m, 3) sender row, receiver row, message type


_ARENA0 = np.zeros(1, dtype=np.int64)
"""the one arena's index, for `Measured.of` (read only)"""
_ARENA0.flags.writeable = False


class CurveTrackingEnv(ParallelEnv, EzPickle):
    """Robots tracking closed curves; see the module docstring for the specification."""

    metadata = {
        "name": "closed_curve_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 20,
        "is_parallelizable": True,
    }

    def __init__(self, **config) -> None:
        EzPickle.__init__(self, **config)
        cfg = EnvConfig.from_kwargs(**config)
        self.cfg = cfg
        self.render_mode = cfg.render_mode
        self.max_cycles = cfg.max_cycles
        self.task = (cfg.task or CurveTask)(cfg)
        """the scenario (`curve_env.scenario`): spawning, curves, layout, observation, rewards, referee"""
        tasks = self.task.tasks
        self.curves: tuple[Curve, ...] = tasks.curves
        self.lengths, self.capacities, self.spacings = tasks.lengths, tasks.capacities, tasks.spacings
        self.fields = tasks.fields  # each implicit curve's own f (None for other kinds)
        check_comm_radius(cfg, self.spacings)
        self.possible_agents = [f"robot_{i}" for i in range(cfg.max_robots)]
        self._slot_of = {a: i for i, a in enumerate(self.possible_agents)}
        self.layout = self.task.layout
        self.codec = ActionCodec(n_curves=cfg.max_curves, max_robots=max(cfg.max_robots, 1))
        self._obs_space = self.layout.space(cfg.obs_mode)
        self._act_space = action_space()
        self.state_space = gymnasium.spaces.Box(
            -4.0, 4.0, shape=(max(cfg.max_robots, 1) * STATE_FIELDS,), dtype=np.float32
        )
        self.reward_terms: tuple[str, ...] = self.task.reward_terms
        """the reward terms this env weighs and reports (`reward_<term>` infos), in order"""
        self.info_keys = info_keys(self.reward_terms, cfg.infos)
        """every agent's info keys (the same each step)"""
        self._info_dicts = info_builder(self.info_keys, {"left": False})
        self._plan = SchedulePlan.for_config(cfg)
        """the schedule as control steps and slots (`curve_env.schedule`)"""
        self.agents: list[str] = []
        self._world: World | None = None  # or a DiscWorld: `worlds.make_world`
        self._bus: MessageBus | None = None
        self._pipe: Pipeline | None = None
        self._ended = False
        self._renderer = None
        self._rng: np.random.Generator | None = None
        self.record = None

    # ----------------------------------------------------------------- API
    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """The (shared) observation space."""
        return self._obs_space

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        """The (shared) action space."""
        return self._act_space

    def encode_action(self, motion, target: int = -1, message: Message | None = None) -> NDArray:
        """One robot's flat action from motion in [-1, 1]^2, a target curve and a message."""
        return self.codec.encode(motion, target, message)

    def decode_action(self, action: NDArray) -> tuple[NDArray, int, Message]:
        """(motion, target curve, Message) from a flat action."""
        return self.codec.decode_one(action)

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode; `seed` an integer >= 0 (None: keep the generator, or draw one
        from the OS on the first reset). `options` (None or a dict) is ignored: the env has none."""
        seed = check_seed(seed)
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be None or a dict, got {shown(options)}")
        if seed is not None or self._rng is None:
            self._rng, _ = seeding.np_random(seed)
        cfg = self.cfg
        if self._world is not None:
            self._world.close()
        self._world = make_world(cfg)
        self._pipe = Pipeline(self.task, 1, [self._rng])
        self._bus = self._pipe.bus
        self._next_slot = self._plan.join_base[-1]  # add_robots' next name
        self._cycle = 0
        self._ended = False
        self._schedule = ScheduleRun(self._plan)
        self._pending_leave: list[int] = []
        self.agents = []
        slots = np.arange(cfg.n_robots, dtype=np.int64)
        poses = self._find_poses(cfg.n_robots)
        if len(poses) < cfg.n_robots:
            raise ValueError(f"could not place n_robots={cfg.n_robots} robots clear of each "
                             "other in the arena")
        self._admit(slots, poses)
        obs, _, infos = self._observe(None)
        return obs, infos

    def step(self, actions: dict):
        self._check_running("step")
        pending = self._pending_leave
        acting = ([a for a in self.agents if self._slot_of[a] not in pending] if pending
                  else list(self.agents))
        dec = self._action_array(actions, acting)
        leavers = list(self._pending_leave)
        self._pending_leave = []
        if leavers:
            self._world.remove(np.asarray(leavers, dtype=np.int64))
            self._bus.leave(np.asarray(leavers, dtype=np.int64))
        st = self._world.drive(dec.motion)
        self._cycle += 1
        if self._schedule.pending(self._cycle):  # joiners change the world: read it after them
            st = None
        scheduled_leavers = self._apply_schedule()
        prev = self.record if leavers else None  # the leavers' last step
        obs, rew, infos = self._observe((acting, dec), st=st)
        for s in leavers:
            name = self.possible_agents[s]
            obs[name] = self._obs_out(self._pipe.last_obs[s].copy())
            rew[name] = 0.0
            infos[name] = self._departure_info(s, prev)
        gone = (set(leavers) | {int(s) for s in scheduled_leavers}
                if leavers or scheduled_leavers.size else None)
        if scheduled_leavers.size:
            self._world.remove(scheduled_leavers)
            self._bus.leave(scheduled_leavers)
        truncate = self._cycle >= self.max_cycles
        self._ended = truncate
        if gone:
            terminations = {a: self._slot_of[a] in gone for a in obs}
            truncations = {a: truncate and not terminations[a] for a in obs}
            self.agents = [] if truncate else [a for a in self.agents if self._slot_of[a] not in gone]
        else:  # nobody left: the same dicts without a lookup per agent
            terminations = dict.fromkeys(obs, False)
            truncations = dict.fromkeys(obs, truncate)
            if truncate:
                self.agents = []
        if self.render_mode == "human":
            self.render()
        return obs, rew, terminations, truncations, infos

    def add_robots(self, k: int) -> dict[str, NDArray]:
        """Add k robots now at clear random poses; returns their first observations.

        They take the next unused names after the schedule's joiners. Raises `ValueError`
        (and changes nothing but, after a pose search, the generator's state) if k is not a
        count >= 0, the names run out (max_robots), more
        robots than the arena takes (`EnvConfig.fit_capacity`) would be in it, no clear poses
        are found, or the episode has not started or has ended.
        """
        self._check_running("add_robots")
        if not isinstance(k, (int, np.integer)) or isinstance(k, bool) or k < 0:
            raise ValueError(f"add_robots needs a count k >= 0, got {shown(k)}")
        free = self.cfg.max_robots - self._next_slot
        if k > free:
            raise ValueError(
                f"add_robots({shown(k)}): only {free} of max_robots={self.cfg.max_robots} names are "
                "left (names are never reused in an episode, and the schedule's joiners keep "
                "theirs)")
        k = int(k)
        present = self._world.slots.size + len(self._schedule.waiting)
        if present + k > self.cfg.fit_capacity():
            raise ValueError(
                f"add_robots({k}): {present + k} robots would not fit in the arena (at most "
                f"{self.cfg.fit_capacity()}, see EnvConfig.fit_capacity)")
        poses = self._find_poses(k)
        if len(poses) < k:
            raise ValueError(f"add_robots({k}): could not place {k} robots clear of the others")
        joined = np.arange(self._next_slot, self._next_slot + k, dtype=np.int64)
        self._next_slot += k
        self._admit(joined, poses)
        obs, _, _ = self._observe(None, only=joined)
        return obs

    def remove_robots(self, names: list[str]) -> None:
        """Mark robots to leave; each appears once with termination True at the next step.

        Raises `ValueError` (and marks nobody) for a name that is unknown, not alive, given
        twice or already marked, one a later schedule event removes by name, or if the episode
        has not started or has ended.
        """
        self._check_running("remove_robots")
        if isinstance(names, str) or not isinstance(names, (list, tuple)):
            raise ValueError(f"remove_robots needs a list of agent names, got {shown(names)}")
        alive = set(self.agents)
        slots: list[int] = []
        for name in names:
            if not isinstance(name, str) or name not in self._slot_of:
                raise ValueError(f"remove_robots: unknown agent {shown(name)}")
            slot = self._slot_of[name]
            if name not in alive or slot in self._pending_leave or slot in slots:
                raise ValueError(f"remove_robots: agent {name!r} is not alive (or is given "
                                 "twice, or already leaves at the next step)")
            if slot in self._schedule.reserved:
                raise ValueError(
                    f"remove_robots: agent {name!r} is removed by schedule[{self._schedule.reserved[slot]}]"
                    " (a scheduled removal by name always finds its robot)")
            slots.append(slot)
        self._pending_leave.extend(slots)

    def _check_running(self, what: str) -> None:
        if self._world is None:
            raise ValueError(f"call reset() before {what}()")
        if self._ended:
            raise ValueError(f"{what}(): the episode has ended (truncated after max_cycles="
                             f"{self.max_cycles} steps); call reset() first")

    def state(self) -> NDArray[np.float32]:
        """Global state: per slot (alive, x, y, cos h, sin h, vx, vy, assigned curve)."""
        n_slots = max(self.cfg.max_robots, 1)
        out = np.zeros((n_slots, STATE_FIELDS), dtype=np.float64)
        if self._world is not None:
            st = self._world.state()
            out[:, 0] = st.alive
            out[:, 1:3] = st.position
            out[:, 3] = np.cos(st.heading)
            out[:, 4] = np.sin(st.heading)
            out[:, 5:7] = st.velocity
            out[:, 7] = self._bus.assigned
            out[~st.alive] = 0.0
        return np.clip(out.reshape(-1), -4.0, 4.0).astype(np.float32)

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        if self._renderer is None:
            from curve_env.render import Renderer

            self._renderer = Renderer(self.cfg.arena, [c.vertices for c in self.curves],
                                      self.cfg.robot.radius, mode=self.render_mode,
                                      fps=self.metadata["render_fps"])
        return self._renderer.draw(self.snapshot())

    def snapshot(self):
        """What the renderer draws: a read-only copy of the last step."""
        from curve_env.render import Snapshot

        rec = self.record
        if rec is None:
            return Snapshot(time=0.0, position=np.zeros((0, 2)), heading=np.zeros(0),
                            assigned=np.zeros(0, dtype=np.int64), slots=np.zeros(0, dtype=np.int64),
                            links=np.zeros((0, 3), dtype=np.int64))
        refused = self._bus.refused[rec.slots].any(axis=1) & (rec.assigned < 0)
        return Snapshot(time=rec.time, position=rec.position.copy(), heading=rec.heading.copy(),
                        assigned=rec.assigned.copy(), slots=rec.slots.copy(),
                        links=rec.links.copy(), refused=refused)

    @property
    def message_counters(self) -> Counters:
        """Episode totals of the message bus (`curve_env.comms.Counters`); all zero before the
        first reset."""
        return Counters() if self._bus is None else self._bus.counters

    @property
    def admission_attempts(self) -> list:
        """Closed admission attempts (`curve_env.comms.Attempt`), oldest first: the last
        `curve_env.comms.MAX_CLOSED`; `message_counters.outcomes` counts all. Empty before the
        first reset."""
        return [] if self._bus is None else list(self._bus.closed)

    @property
    def assigned(self) -> dict[str, int]:
        """Curve index each alive agent is admitted to (-1 none)."""
        return {a: int(self._bus.assigned[self._slot_of[a]]) for a in self.agents}

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._world is not None:
            self._world.close()
            self._world = None

    # ------------------------------------------------------------ internals
    def _action_array(self, actions: dict, acting: list[str]) -> DecodedActions:
        """The decoded actions of the agents `acting`, in order, from `actions` (agent ->
        action); ValueError naming the first stray, missing, malformed or non-finite one."""
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> action, got {type(actions).__name__}")
        try:  # fast path: every action present, numeric and of the right shape
            rows = [actions[name] for name in acting]
            out = np.array(rows)  # float32 or float64 as given: the codec reads either
            if out.dtype != np.float32 and out.dtype != np.float64:
                out = np.array(rows, dtype=np.float64)  # ints, bools, ...: numpy's conversion
        except (KeyError, TypeError, ValueError):
            out = None  # `_checked_actions` names the first offending agent
        # as many actions as actors, each of them named: no other name (no stray) to check
        if len(actions) != len(acting) or out is None:
            self._check_stray(actions)
        if out is not None and out.shape == (len(acting), ACTION_DIM):
            dec = self.codec.decode_finite(out)  # None: a NaN or inf, named below
            if dec is not None:
                return dec
        return self.codec.decode(self._checked_actions(actions, acting))

    def _check_stray(self, actions: dict) -> None:
        """ValueError naming the first agent of `actions` (in the dict's order) that is not
        alive (with `dead_actions="raise"`) or unknown."""
        stray = actions.keys() - set(self.agents)  # a set operation, no per-agent loop
        if stray:
            bad = stray if self.cfg.dead_actions == "raise" else stray - self._slot_of.keys()
            if bad:
                name = next(a for a in actions if a in bad)  # the first one, in the dict's order
                kind = "unknown" if name not in self._slot_of else "not alive"
                raise ValueError(f"action for {kind} agent {name!r}")

    @staticmethod
    def _checked_actions(actions: dict, acting: list[str]) -> NDArray[np.float64]:
        """(n, ACTION_DIM) the actions of `acting`, one at a time; ValueError naming the first
        agent whose action is missing, not numeric, of the wrong shape, or not finite."""
        out = np.zeros((len(acting), ACTION_DIM), dtype=np.float64)
        for r, name in enumerate(acting):
            if name not in actions:
                raise ValueError(f"missing action for agent {name!r}")
            try:
                a = np.asarray(actions[name], dtype=np.float64)
            except (TypeError, ValueError) as err:
                raise ValueError(f"action of agent {name!r} is not numeric: {err}") from None
            if a.shape != (ACTION_DIM,):
                raise ValueError(f"action of agent {name!r} has shape {a.shape}, expected ({ACTION_DIM},)")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"action of agent {name!r} contains NaN or inf: {a.tolist()}")
            out[r] = a
        return out

    def _find_poses(self, k: int) -> NDArray:
        """Up to k clear positions (m, 2) [m] for robots joining now (`CurveTask.spawn`)."""
        return self.task.spawn(self._rng, self._world.live().position, k)

    def _admit(self, slots: NDArray[np.int64], positions: NDArray) -> None:
        """Put robots into empty `slots` (k,) ascending at `positions` (k, 2) [m], at rest with
        random headings (holonomic: 0), and make them agents."""
        k = slots.size
        if k == 0:
            return
        headings = self.task.headings(self._rng, k)
        add_robots(self._world.add, slots, positions, headings)
        self._pipe.joined(slots)
        self.agents = sorted(self.agents + [self.possible_agents[s] for s in slots],
                             key=self._slot_of.__getitem__)

    def _place(self, slots: NDArray[np.int64]) -> int:
        """Admit the first of `slots` (scheduled joiners) as far as clear poses are found;
        returns how many."""
        poses = self._find_poses(slots.size)
        if len(poses):
            self._admit(slots[:len(poses)], poses)
        return len(poses)

    def _apply_schedule(self) -> NDArray[np.int64]:
        """Run the schedule's events due at this step (`ScheduleEvent` gives the semantics):
        admit joiners, return the slots of the leavers (still in the world)."""
        if not self._schedule.pending(self._cycle):
            return NO_SLOTS
        return self._schedule.apply(self._cycle, self._rng, lambda: self._world.slots, self._place)

    def _observe(self, acted, only=None, st: LiveState | None = None):
        """Observe every alive robot; `acted` = (names, DecodedActions) of this step's actors,
        `st` the world's live state if the caller has it (else it is read here).

        Only a step (`acted` given) sends and delivers messages. `reset` and `add_robots`
        (`acted` None) observe without stepping the bus: nobody has sent anything, and
        `add_robots` (`only` = the joiners' slots) changes the stored state of no robot but the
        joiners (their target, last observation) and keeps the last step's `record`."""
        if st is None:
            st = self._world.live()
        if acted is not None:
            acting, dec = acted
            if len(acting) == st.slots.size:
                # the actors are alive robots, so as many as there are alive are all of them,
                # in slot order: the world's own array tells the pipeline so, no comparison
                acted = (st.slots, dec)
            else:  # their slots, ascending (the agents are in slot order)
                acted = (np.fromiter(map(self._slot_of.__getitem__, acting), np.int64,
                                     len(acting)), dec)
        out: Observed = self._pipe.observe(Measured.of(_ARENA0, [st]), self._cycle, acted, only)
        if only is None:
            self._record, self._record_of = None, (self._cycle, st, out)  # built when read
            keep = slice(None)  # every row: views, no gathers
        else:
            keep = np.flatnonzero(np.isin(st.slots, only))
        obs_d, rew_d, info_d = self._agent_dicts(keep, st.slots, out)
        if self.cfg.obs_mode == "dict":
            obs_d = {a: self.layout.as_dict(o) for a, o in obs_d.items()}
        return obs_d, rew_d, info_d

    @property
    def record(self) -> StepRecord | None:
        """The last step's `StepRecord` (None before the first reset); built when first read
        after the step, from the arrays the step produced."""
        if self._record is None and self._record_of is not None:
            self._record = self._step_record(*self._record_of)
        return self._record

    @record.setter
    def record(self, rec: StepRecord | None) -> None:
        self._record, self._record_of = rec, None

    def _step_record(self, cycle: int, st, out: Observed) -> StepRecord:
        """The `StepRecord` of control step `cycle` from the world's live state `st` after it
        and what the pipeline made of it (`out`); copies of the per-row results the pipeline
        holds for its next step (`fused.Scratch`)."""
        return StepRecord(
            time=cycle * self.cfg.control_dt, slots=st.slots, position=st.position,
            heading=st.heading, velocity=st.velocity, target=out.target, assigned=out.assigned,
            u=out.u.copy(), distance=out.distance.copy(), along_speed=out.along_speed.copy(),
            desired_speed=out.desired_speed, ring_gap=out.ring_gap.copy(),
            has_ring=out.has_ring.copy(), robot_contacts=st.robot_contacts,
            wall_contacts=st.wall_contacts, reward=out.reward.copy(),
            terms=dict(zip(self.reward_terms, out.terms.copy())), links=out.links,
        )

    def _obs_out(self, row: NDArray[np.float32]):
        """A stored (D,) observation row (normalised already) as the env returns it."""
        return self.layout.as_dict(row) if self.cfg.obs_mode == "dict" else row

    def _agent_dicts(self, keep: NDArray[np.int64] | slice, slots: NDArray[np.int64],
                     out: Observed):
        """The observation, reward and info dicts of rows `keep` (indices, or slice(None):
        every row) of a step's rows (robots in `slots`, the pipeline's results `out`)."""
        if isinstance(keep, slice) and len(self.agents) == slots.size:
            names = self.agents  # the alive robots are the agents (they are in slot order)
        else:
            names = list(map(self.possible_agents.__getitem__, slots[keep].tolist()))
        every = isinstance(keep, slice)  # every row: the arrays themselves, no views
        obs_d = dict(zip(names, out.obs if every else out.obs[keep]))
        rew_d = dict(zip(names, (out.reward if every else out.reward[keep]).tolist()))
        mode = self.cfg.infos
        if mode == "none":
            return obs_d, rew_d, {a: {} for a in names}
        if mode == "full" and every and out.info_floats is not None:
            cols = out.info_floats.tolist()  # terms, u, distance, along speed: one call
            more = (out.target, out.assigned, out.robot_contacts, out.wall_contacts, out.sent)
        else:
            cols = (out.terms if every else out.terms[:, keep]).tolist()
            more = (out.u, out.distance, out.along_speed, out.target, out.assigned,
                    out.robot_contacts, out.wall_contacts, out.sent) if mode == "full" else ()
        cols += [a.tolist() for a in more] if every else [a[keep].tolist() for a in more]
        return obs_d, rew_d, self._info_dicts(names, *cols)

    def _departure_info(self, slot: int, prev: StepRecord) -> dict:
        """The info of a robot taken out by `remove_robots` in the step it did not act in."""
        mode = self.cfg.infos
        if mode == "none":
            return {}
        idle = (0.0,) * len(self.reward_terms)
        if mode == "light":
            return dict(zip(self.info_keys, (*idle, True)))
        r = int(np.searchsorted(prev.slots, slot))  # slots are ascending
        return dict(zip(self.info_keys, (*idle, float(prev.u[r]), float(prev.distance[r]),
                                    float(prev.along_speed[r]), int(prev.target[r]),
                                    int(prev.assigned[r]), 0, 0, 0, True)))

