"""B arenas of the whole curve-tracking task in one env: (B, S, ...) arrays, no agent dicts.

    import curve_env
    env = curve_env.batched_env(1024, curves=("circle", "ellipse"), n_robots=10)
    obs, infos = env.reset(seed=0)                 # obs (B, S, D) float32
    obs, rew, term, trunc, infos = env.step(actions)   # actions (B, S, 9)

Description
-----------
Every arena is a `CurveTrackingEnv` episode of the same config (same curves, robots, admission
messages, schedule of joins and leaves, unicycle or holonomic actuation), run by the same
pipeline (`curve_env.pipeline`, with B arenas where the PettingZoo env has one) and the same
schedule (`curve_env.schedule`). Arena b with seed s gives bitwise the observations, rewards,
terminations and infos `CurveTrackingEnv(**config).reset(seed=s)` gives when driven by the same
actions. S = max_robots slots per arena; slot i is the env's `robot_i`.

Action Space
------------
(B, S, 9) float, each row the PettingZoo env's action (`curve_env.spaces`; message uids are
slots of the robot's own arena). Rows of slots not alive are ignored; a NaN or inf in an alive
row, a wrong shape or a non-numeric array raise ValueError naming `actions`.

Observation Space
-----------------
(B, S, D) float32: rows of alive slots as the PettingZoo env's (`obs_mode` "raw" or
"normalized"), zeros elsewhere. `alive` (B, S) says which slots hold a robot now.

Rewards, Infos
--------------
rewards (B, S) float64 (0 where no robot acted). infos: for every key of `info_keys` (the env's
per-agent keys: `reward_<term>`, and with `infos="full"` u, distance, ..., messages_sent) a
(B, S) array, plus

* "alive" (B, S) bool: the slots holding a robot after the step (of an arena's next episode
  where it ended);
* "ended" (B,) bool: the arena's episode ended at this step and it has started the next one;
* on a step where some arena ended only: "final_obs" (B, S, D), this step's observations of
  every arena before any restart (for an ended arena its episode's last ones; `obs` holds its
  next episode's first), "episode_length" (B,) int64, the control steps of the episodes
  that ended (0 for the arenas that go on), and "final_counters" (B, T) int64, the message
  counters of the episodes that ended (as `arena_counters`; 0 for the arenas that go on).

Episode End
-----------
Each arena's episode ends when its `CurveTrackingEnv` episode would, and the arena starts its
next one at once, by itself (the others go on untouched):

* terminated: its last robots left (schedule) at this step, termination True for them; an
  arena that starts empty (n_robots = 0) is not ended by being empty, it waits for its joiners;
* truncated: its episode has run `max_cycles` steps, truncation True for its robots that did
  not leave at that step.

The next episode continues the arena's own generator, as `CurveTrackingEnv.reset()` without a
seed does after an episode, which is what `training.vec_env.CurveVecEnv` does to a copy whose
episode ended: arena b over any number of episodes is bitwise the single env reset with
`arena_seeds[b]` and then reset without a seed at each end (tests/test_batched_env.py).
Per-arena counters: `episodes` (B,) the episodes each arena has started since `reset`,
`cycles` (B,) the control steps of each arena's current episode, `arena_seeds` (B,) the seed
each arena's generator was made from.

Arguments
---------
n_arenas: B >= 1; every other key is `curve_env.config.EnvConfig`'s (render_mode must be None,
obs_mode "raw" or "normalized"; `add_robots` / `remove_robots` have no batched form).
Message counters: `arena_counters` (B, T) int64 counts each arena's current episode, columns
`counter_names` (`curve_env.comms.COUNTER_NAMES`: `Counters`' fields, by_type_<type> and
outcome_<outcome> spelled out, as `Counters.flat()`); `message_counters` (a `Counters`) totals
every arena's episodes since `reset`.
"""

from __future__ import annotations

from functools import partial

import numba
import numpy as np
from gymnasium.utils import seeding
from numpy.typing import NDArray

from curve_env.comms import COUNTER_NAMES, Counters
from curve_env.config import EnvConfig, shown
from curve_env.env import check_comm_radius, check_seed, info_keys
from curve_env.pipeline import Observed, Pipeline
from curve_env.robot import drive_commands
from curve_env.scenario import CurveTask
from curve_env.schedule import SchedulePlan, ScheduleRun
from curve_env.spaces import ACTION_DIM, ActionCodec, action_space
from curve_env.worlds import add_robots, make_stack

MAX_ARENAS = 1 << 16
"""upper bound of n_arenas (per-arena worlds and per-row arrays of B * S rows)"""
MAX_ROWS = 1 << 24
"""upper bound of B * S: the bus writes global rows into float32 inbox fields, exact below 2^24"""
_INT_INFO = frozenset({"target", "assigned", "robot_contacts", "wall_contacts", "messages_sent"})


def batched_env(n_arenas: int, **config) -> BatchedCurveEnv:
    """`BatchedCurveEnv(n_arenas, **config)`."""
    return BatchedCurveEnv(n_arenas, **config)


class BatchedCurveEnv:
    """B arenas of the curve-tracking task; see the module docstring for the specification."""

    def __init__(self, n_arenas: int, **config) -> None:
        if (isinstance(n_arenas, bool) or not isinstance(n_arenas, (int, np.integer))
                or not 1 <= n_arenas <= MAX_ARENAS):
            raise ValueError(f"n_arenas must be an integer in [1, {MAX_ARENAS}], got "
                             f"{shown(n_arenas)}")
        cfg = EnvConfig.from_kwargs(**config)
        if cfg.render_mode is not None:
            raise ValueError(f"render_mode: the batched env does not render, got {cfg.render_mode!r}")
        if cfg.obs_mode == "dict":
            raise ValueError("obs_mode: the batched env gives arrays ('raw' or 'normalized'), "
                             "got 'dict'")
        self.cfg = cfg
        self.n_arenas = int(n_arenas)
        self.n_slots = max(cfg.max_robots, 1)
        if self.n_arenas * self.n_slots > MAX_ROWS:
            raise ValueError(f"n_arenas={self.n_arenas} x max_robots={self.n_slots} slots exceeds "
                             f"{MAX_ROWS} rows")
        self.max_cycles = cfg.max_cycles
        self.task = (cfg.task or CurveTask)(cfg)
        tasks = self.task.tasks
        self.curves = tasks.curves
        self.lengths, self.capacities, self.spacings = tasks.lengths, tasks.capacities, tasks.spacings
        self.fields = tasks.fields
        check_comm_radius(cfg, self.spacings)
        self.layout = self.task.layout
        self.codec = ActionCodec(n_curves=cfg.max_curves, max_robots=self.n_slots)
        self.single_observation_space = self.layout.space(cfg.obs_mode)
        self.single_action_space = action_space()
        self.reward_terms: tuple[str, ...] = self.task.reward_terms
        self.counter_names = COUNTER_NAMES
        """the columns of `arena_counters` and infos["final_counters"]"""
        self.info_keys = info_keys(self.reward_terms, cfg.infos)
        """the per-robot info keys, each a (B, S) array in `infos`"""
        self._plan = SchedulePlan.for_config(cfg)
        B, S = self.n_arenas, self.n_slots
        self.alive = np.zeros((B, S), dtype=bool)
        """(B, S) slots holding a robot now"""
        self.arena_seeds = np.zeros(B, dtype=np.int64)
        """(B,) the seed each arena's generator was made from (its later episodes continue it)"""
        self.episodes = np.zeros(B, dtype=np.int64)
        """(B,) episodes each arena has started since `reset`"""
        self.cycles = np.zeros(B, dtype=np.int64)
        """(B,) control steps of each arena's current episode"""
        self.clock = 0
        """control steps since `reset` (the message bus's time: delays are differences of it)"""
        self._physics = make_stack(cfg, B)
        self._pipe: Pipeline | None = None
        self._rngs: list[np.random.Generator | None] = [None] * B
        self._runs = [ScheduleRun(self._plan) for _ in range(B)]
        self._joining: dict[int, tuple[NDArray[np.int64], NDArray, NDArray]] = {}
        """arena -> (slots, positions [m], headings [rad]) of robots placed, not yet added"""
        self._due = np.zeros(B, dtype=np.int64)
        """(B,) the control step of its episode before which an arena's schedule has nothing due"""

    # ----------------------------------------------------------------- API
    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start every arena's episode. `seed` (an integer >= 0) seeds the generator the
        arenas' seeds are drawn from; `options={"arena_seeds": (B,) ints >= 0 or None}` gives
        them instead. An arena whose seed is None (all of them when `seed` and the option are
        None) keeps its generator, as `CurveTrackingEnv.reset()` does, or on the first reset
        gets one seeded from the OS. Returns (obs (B, S, D), infos)."""
        seed = check_seed(seed)
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be None or a dict, got {shown(options)}")
        options = options or {}
        if options.keys() - {"arena_seeds"}:
            raise ValueError(f"options: unknown keys {sorted(options.keys() - {'arena_seeds'})}")
        B = self.n_arenas
        if "arena_seeds" in options:
            seeds = _seed_list(options["arena_seeds"], B)
        elif seed is not None:
            seeds = np.random.default_rng(seed).integers(0, 2**63 - 1, size=B).tolist()
        else:
            seeds = [None] * B
        fresh = [b for b, s in enumerate(seeds) if s is None and self._rngs[b] is None]
        if fresh:
            drawn = np.random.default_rng().integers(0, 2**63 - 1, size=len(fresh)).tolist()
            for b, s in zip(fresh, drawn):
                seeds[b] = s
        for b, s in enumerate(seeds):
            if s is not None:
                self._rngs[b] = seeding.np_random(s)[0]
                self.arena_seeds[b] = s
        self._pipe = Pipeline(self.task, B, self._rngs, keep_obs=False)  # no leaver's obs
        self.episodes[:] = 0
        self.cycles[:] = 0
        self.clock = 0
        self.alive[:] = False
        for b in range(B):
            self._start(b)
        self._add_joining()
        out = self._pipe.observe(self._physics.live(), self.clock, None)
        obs = self._per_slot(out.rows, out.obs, np.float32)
        infos = self._infos(out)
        infos["alive"] = self.alive.copy()
        infos["ended"] = np.zeros(self.n_arenas, dtype=bool)
        return obs.reshape(self.n_arenas, self.n_slots, -1), infos

    def step(self, actions: NDArray):
        """One control step of every arena; see the module docstring."""
        if self._pipe is None:
            raise ValueError("call reset() before step()")
        B, S = self.n_arenas, self.n_slots
        act = self._action_rows(actions)
        dec = self.codec.decode(act)
        rows = np.flatnonzero(self.alive.reshape(-1))
        cfg = self.cfg
        had = self.alive.any(axis=1)
        self._physics.step(drive_commands(dec.motion, cfg.robot, cfg.actuation))
        self.clock += 1
        self.cycles += 1
        leavers = self._apply_schedules()
        out = self._pipe.observe(self._physics.live(), self.clock, (rows, dec))
        obs = self._per_slot(out.rows, out.obs, np.float32, owned=True)
        reward = self._per_slot(out.rows, out.reward, np.float64)
        term = np.zeros(B * S, dtype=bool)
        if leavers:
            arenas = np.repeat([b for b, _ in leavers], [gone.size for _, gone in leavers])
            slots = np.concatenate([gone for _, gone in leavers])
            self._physics.remove_many(arenas, slots)
            self._pipe.bus.leave(arenas * S + slots)  # arena-major: the order of one by one
            term[arenas * S + slots] = True
        infos = self._infos(out)
        self.alive.reshape(-1)[:] = False
        self.alive.reshape(-1)[out.rows] = True
        self.alive.reshape(-1)[term] = False
        trunc = np.zeros(B * S, dtype=bool)
        timed = self.cycles >= self.max_cycles
        if timed.any():
            limit = out.rows[timed[out.rows // S]]
            trunc[limit] = ~term[limit]
        ended = timed | (had & ~self.alive.any(axis=1))
        if ended.any():
            infos["final_obs"] = obs.reshape(B, S, -1).copy()
            infos["episode_length"] = np.where(ended, self.cycles, 0)
            infos["final_counters"] = np.where(ended[:, None], self.arena_counters, 0)
            obs = self._restart(np.flatnonzero(ended), obs)
        infos["alive"] = self.alive.copy()
        infos["ended"] = ended
        return (obs.reshape(B, S, -1), reward.reshape(B, S), term.reshape(B, S),
                trunc.reshape(B, S), infos)

    @property
    def message_counters(self) -> Counters:
        """Totals of the message bus over every arena's episodes since `reset`."""
        return Counters() if self._pipe is None else self._pipe.bus.counters

    @property
    def arena_counters(self) -> NDArray[np.int64]:
        """(B, T) each arena's message counters in its current episode, columns
        `counter_names`."""
        if self._pipe is None:
            return np.zeros((self.n_arenas, len(COUNTER_NAMES)), dtype=np.int64)
        return self._pipe.bus.arena_counters()

    def assigned(self) -> NDArray[np.int64]:
        """(B, S) the curve each slot's robot is admitted to, -1 none (or no robot)."""
        B, S = self.n_arenas, self.n_slots
        if self._pipe is None:
            return np.full((B, S), -1, dtype=np.int64)
        rows = np.arange(B * S)
        return np.where(self.alive.reshape(-1), self._pipe.assigned_local(rows), -1).reshape(B, S)

    def close(self) -> None:
        self._physics.close()

    # ------------------------------------------------------------ internals
    def _apply_schedules(self) -> list[tuple[int, NDArray[np.int64]]]:
        """Run the schedule events due now in the arenas that have some (joiners admitted);
        returns (arena, its leavers' slots) for the arenas where robots leave."""
        leavers = []
        for b in np.flatnonzero(self.cycles >= self._due).tolist():
            run, cycle = self._runs[b], int(self.cycles[b])
            if run.pending(cycle):
                gone = run.apply(cycle, self._rngs[b], lambda b=b: self._slots(b),
                                 lambda slots, b=b: self._place(b, slots))
                if gone.size:
                    leavers.append((b, gone))
            self._due[b] = self._next_due(b)
        self._add_joining()
        return leavers

    def _next_due(self, b: int) -> int:
        """The next control step of arena b's episode at which its schedule has something due
        (a waiting joiner: the next one), so that the steps before it skip its schedule."""
        run, fire = self._runs[b], self._plan.fire
        if run.waiting:
            return int(self.cycles[b]) + 1
        return fire[run.event_i] if run.event_i < len(fire) else self.max_cycles + 1

    def _start(self, b: int) -> None:
        """Arena b's episode begins: a fresh world with the config's n_robots robots placed
        by its generator (as `CurveTrackingEnv.reset` does), its schedule from the start."""
        n = self.cfg.n_robots
        self._physics.restart(b)
        self._runs[b] = ScheduleRun(self._plan)
        self.cycles[b] = 0
        poses = self.task.spawn(self._rngs[b], self._positions(b), n)
        if len(poses) < n:
            raise ValueError(f"could not place n_robots={n} robots clear of each other in "
                             f"arena {b} (seed {int(self.arena_seeds[b])})")
        self._admit(b, np.arange(n, dtype=np.int64), poses)
        self.episodes[b] += 1
        self._due[b] = self._next_due(b)

    def _admit(self, b: int, slots: NDArray[np.int64], positions: NDArray) -> None:
        """Put robots into arena b's empty `slots` (k,) at `positions` (k, 2) [m]: their
        headings drawn now, the robots kept in `_joining` until `_add_joining` adds those of
        every arena at once."""
        k = slots.size
        if k == 0:
            return
        headings = self.task.headings(self._rngs[b], k)
        if b in self._joining:  # one entry per arena (`_slots`, `_positions` add it first)
            self._add_joining()
        self._joining[b] = (slots, positions, headings)

    def _add_joining(self) -> None:
        """Add the robots `_admit` kept, of every arena in one call where the physics can
        (else, or where a check fails, arena by arena as `add_robots`: the same errors)."""
        if not self._joining:
            return
        joining, self._joining = self._joining, {}
        order = sorted(joining)
        slots = [joining[b][0] for b in order]
        arenas = np.repeat(np.asarray(order, dtype=np.int64), [s.size for s in slots])
        slots = np.concatenate(slots).astype(np.int64)
        try:
            positions = np.concatenate([joining[b][1] for b in order]).astype(np.float64)
            headings = np.concatenate([joining[b][2] for b in order]).astype(np.float64)
            added = self._physics.add_many(arenas, slots, positions, headings)
        except ValueError:  # shapes that do not concatenate: `add` names the problem
            added = False
        if not added:
            for b in order:
                add_robots(partial(self._physics.add, b), *joining[b])
        rows = arenas * self.n_slots + slots
        self._pipe.joined(rows)
        self.alive.reshape(-1)[rows] = True

    def _slots(self, b: int) -> NDArray[np.int64]:
        """(n,) arena b's occupied slots, robots kept in `_joining` included (ascending)."""
        if b in self._joining:
            self._add_joining()
        return self._physics.slots(b)

    def _positions(self, b: int) -> NDArray[np.float64]:
        """(n, 2) [m] arena b's robots' positions, robots kept in `_joining` included."""
        if b in self._joining:
            self._add_joining()
        return self._physics.positions(b)

    def _place(self, b: int, slots: NDArray[np.int64]) -> int:
        """Admit the first of `slots` (arena b's scheduled joiners) as far as clear poses are
        found; returns how many."""
        poses = self.task.spawn(self._rngs[b], self._positions(b), slots.size)
        if len(poses):
            self._admit(b, slots[:len(poses)], poses)
        return len(poses)

    def _restart(self, arenas: NDArray[np.int64], obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """Start the next episode of `arenas` (ascending), each continuing its generator;
        `obs` (B * S, D) with their rows replaced by the new episodes' first observations.
        The other arenas' worlds, pipeline rows and schedules are not touched."""
        self._pipe.restart(arenas)
        self.alive[arenas] = False
        for b in arenas.tolist():
            self._start(b)
        self._add_joining()
        out = self._pipe.observe(self._physics.live(arenas), self.clock, None)
        S = self.n_slots
        rows = (arenas[:, None] * S + np.arange(S)).reshape(-1)
        obs[rows] = 0.0
        obs[out.rows] = out.obs
        return obs

    def _action_rows(self, actions) -> NDArray[np.float64]:
        """The alive slots' actions (n, 9) float64, arena-major, from (B, S, 9)."""
        B, S = self.n_arenas, self.n_slots
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"actions must be a numeric array (B, S, {ACTION_DIM}): {err}") from None
        if a.shape != (B, S, ACTION_DIM):
            raise ValueError(f"actions must have shape ({B}, {S}, {ACTION_DIM}), got {a.shape}")
        rows = a.reshape(B * S, ACTION_DIM)[self.alive.reshape(-1)]
        if not np.isfinite(rows).all():
            bad = np.argwhere(~np.isfinite(a).all(axis=2) & self.alive)[0]
            raise ValueError(f"actions[{bad[0]}, {bad[1]}] (an alive robot's) contains NaN or inf")
        return rows

    def _infos(self, out: Observed) -> dict[str, NDArray]:
        """The per-robot info keys as (B, S) arrays from the rows of `out` (0 elsewhere)."""
        B, S = self.n_arenas, self.n_slots
        cols = dict(zip((f"reward_{t}" for t in self.reward_terms), out.terms))
        if self.cfg.infos == "full":
            cols.update(u=out.u, distance=out.distance, along_speed=out.along_speed,
                        target=out.target, assigned=out.assigned,
                        robot_contacts=out.robot_contacts, wall_contacts=out.wall_contacts,
                        messages_sent=out.sent)
        infos: dict[str, NDArray] = {}
        for key in self.info_keys:
            if key == "left":  # only remove_robots' leavers (no batched form) have it True
                infos[key] = np.zeros((B, S), dtype=bool)
                continue
            infos[key] = self._per_slot(out.rows, cols[key], np.int64 if key in _INT_INFO
                                        else np.float64).reshape(B, S)
        return infos

    def _per_slot(self, rows: NDArray[np.int64], values: NDArray, dtype,
                  owned: bool = False) -> NDArray:
        """(B * S, ...) a new array of `values` (n, ...) at the global `rows` (ascending) as
        `dtype`, zeros at the other slots; `owned`: `values` is a new array nobody else holds
        (this step's observations), returned itself where it already is that array."""
        m = self.n_arenas * self.n_slots
        values = np.asarray(values, dtype=dtype)
        if rows.size == m:  # every slot: rows are 0 .. B S - 1
            return values if owned and values.flags.c_contiguous else values.copy()
        k = int(np.prod(values.shape[1:], dtype=np.int64))
        flat = np.ascontiguousarray(values).reshape(rows.size, k)
        return _scatter_rows(flat, rows, m).reshape((m,) + values.shape[1:])


@numba.njit(cache=True)
def _scatter_rows(values, rows, m):  # pragma: no cover
    """(m, k) zeros with row rows[i] = values[i] (values (n, k), rows (n,) ascending): one
    pass over the output instead of zeros and a scattered write."""
    k = values.shape[1]
    out = np.empty((m, k), dtype=values.dtype)
    i = 0
    for r in range(m):  # element loops: a row slice per row costs more than its copy
        if i < rows.shape[0] and rows[i] == r:
            for c in range(k):
                out[r, c] = values[i, c]
            i += 1
        else:
            for c in range(k):
                out[r, c] = 0
    return out


def _seed_list(seeds, n: int) -> list[int | None]:
    """`options["arena_seeds"]` as n seeds (ints >= 0 or None); ValueError naming it."""
    if isinstance(seeds, (str, bytes)) or not hasattr(seeds, "__len__") or len(seeds) != n:
        raise ValueError(f"options['arena_seeds'] must hold {n} seeds, got {shown(seeds)}")
    out = []
    for b, s in enumerate(seeds):
        try:
            out.append(check_seed(s))
        except ValueError:
            raise ValueError(f"options['arena_seeds'][{b}] must be None or an integer >= 0, "
                             f"got {shown(s)}") from None
    return out
