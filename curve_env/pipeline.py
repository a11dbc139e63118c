"""The measure -> communicate -> observe -> reward phases of a step, over the robots of B arenas.

One implementation for every front end: `CurveTrackingEnv` runs it with B = 1 arena,
`curve_env.batched_env.BatchedCurveEnv` with B arenas. Rows are the alive robots of every arena,
arena-major, slots ascending within an arena; a robot's global row is arena * S + slot (S slots
per arena). Arenas never see each other, without a loop over arenas in Python:

- neighbours (sensing) and rings are searched within each arena's rows by compiled kernels
  (`neighbours.nearest_grouped`, `neighbours.ring_rows_grouped`);
- one `MessageBus` carries every arena's messages over B * S slots and B * C curves (arena b's
  curve c is b * C + c): the uids in actions (local slots) become global rows before the bus
  and the inbox's uids local again after it, so a message only ever reaches, and a claim only
  ever counts, robots of its own arena (the bus compares positions of those only, so local
  positions are enough);
- observations use local positions and local uids, as a single arena does.

The per-robot memory between steps (projection hints, target curves, last observations if
kept) is held here, indexed by global row. Message loss draws from each arena's own generator.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cache

import numba
import numpy as np
from numpy.typing import NDArray

from curve_env import fused, neighbours, observations, rewards, targets
from curve_env.comms import CommsStep, MessageBus, uid_j_names_robot
from curve_env.curves import Curve
from curve_env.physics import LiveState
from curve_env.scenario import CurveTask
from curve_env.spaces import DecodedActions, MsgType
from curve_env.tasks import field_at


@dataclass(slots=True)
class Measured:
    """The robots' state after the physics step; rows = alive robots, arena-major (not frozen,
    as `curve_env.observations.ObsInputs`: one per step, nothing writes to it; slotted, so no
    `__dict__` is made either)."""

    arena: NDArray[np.int64]  # (n,) arena of each row
    slot: NDArray[np.int64]  # (n,) slot (local uid) of each row, ascending within an arena
    position: NDArray[np.float64]  # (n, 2) arena frame [m]
    heading: NDArray[np.float64]  # (n,) [rad]
    velocity: NDArray[np.float64]  # (n, 2) [m/s]
    angular_velocity: NDArray[np.float64]  # (n,) [rad/s]
    robot_contacts: NDArray[np.int64]  # (n,) during the step
    wall_contacts: NDArray[np.int64]  # (n,)

    @classmethod
    def of(cls, arenas: NDArray[np.int64], lives: list[LiveState]) -> Measured:
        """The rows of the worlds' live states `lives`, one per arena of `arenas` (ascending)."""
        if len(lives) == 1:
            st = lives[0]
            b = int(arenas[0])  # (np.zeros for arena 0: a third of np.full's time)
            arena = np.zeros(st.slots.size, dtype=np.int64) if b == 0 else np.full(
                st.slots.size, b, dtype=np.int64)
            return cls(arena=arena,
                       slot=st.slots, position=st.position, heading=st.heading,
                       velocity=st.velocity, angular_velocity=st.angular_velocity,
                       robot_contacts=st.robot_contacts, wall_contacts=st.wall_contacts)
        sizes = [st.slots.size for st in lives]
        return cls(
            arena=np.repeat(np.asarray(arenas, dtype=np.int64), sizes),
            slot=np.concatenate([st.slots for st in lives]),
            position=np.concatenate([st.position for st in lives]),
            heading=np.concatenate([st.heading for st in lives]),
            velocity=np.concatenate([st.velocity for st in lives]),
            angular_velocity=np.concatenate([st.angular_velocity for st in lives]),
            robot_contacts=np.concatenate([st.robot_contacts for st in lives]),
            wall_contacts=np.concatenate([st.wall_contacts for st in lives]),
        )


@dataclass(slots=True)
class Observed:
    """What the phases produced for the rows of a `Measured` (not frozen, as `Measured`).

    `obs` is new at each `observe`; other arrays may be the pipeline's own (`fused.Scratch`),
    rewritten by its next `observe`: a caller copies what it keeps."""

    rows: NDArray[np.int64]  # (n,) global rows
    obs: NDArray[np.float32]  # (n, D)
    reward: NDArray[np.float64]  # (n,)
    terms: NDArray[np.float64]  # (T, n) unweighted, in the task's `reward_terms` order
    target: NDArray[np.int64]  # (n,) target curve (local index)
    assigned: NDArray[np.int64]  # (n,) admitted curve (local index), -1 none
    u: NDArray[np.float64]  # (n,) arc length on the target curve [m]
    distance: NDArray[np.float64]  # (n,) signed distance to it [m]
    along_speed: NDArray[np.float64]  # (n,) [m/s]
    desired_speed: NDArray[np.float64]  # (n,) [m/s]
    ring_gap: NDArray[np.float64]  # (n, 2) [m]
    has_ring: NDArray[np.bool_]  # (n,)
    sent: NDArray[np.int64]  # (n,) messages sent this step
    robot_contacts: NDArray[np.int64]  # (n,) during the step
    wall_contacts: NDArray[np.int64]  # (n,)
    links: NDArray[np.int64]  # (m, 3) sender row, receiver row, message type
    info_floats: NDArray[np.float64] | None = None
    """(T + 3, n) `terms`, `u`, `distance` and `along_speed` where they are the rows of one
    array (`fused.Scratch.info_floats`), else None"""


class Pipeline:
    """The step's phases after physics for B arenas of S slots each (one task, one bus)."""

    def __init__(self, task: CurveTask, n_arenas: int, rngs: list[np.random.Generator],
                 keep_obs: bool = True) -> None:
        """`rngs` holds each arena's generator (message loss draws from it); the caller may
        replace an arena's entry in that list when the arena starts a new episode.
        `keep_obs`: keep each row's last observation (`last_obs`; the PettingZoo env returns
        it for a robot that leaves), else `last_obs` is None."""
        cfg = task.cfg
        self.task = task
        self.cfg = cfg
        self.n_arenas = int(n_arenas)
        self.n_slots = max(cfg.max_robots, 1)
        tasks = task.tasks
        self.curves: tuple[Curve, ...] = tasks.curves
        self.n_curves = len(self.curves)
        self.lengths, self.spacings, self.fields = tasks.lengths, tasks.spacings, tasks.fields
        self.reward_terms = task.reward_terms
        self._preview = np.asarray(cfg.preview_distances, dtype=np.float64)
        rows = self.n_arenas * self.n_slots
        self.bus = MessageBus(rows, np.tile(tasks.capacities, self.n_arenas), cfg.comm_radius,
                              cfg.n_inbox, cfg.claim_tolerance, protocol=cfg.protocol,
                              referee=task.referee, loss=cfg.message_loss,
                              delay=cfg.message_delay, rng=rngs, rng_slots=self.n_slots)
        """every arena's messages and admission state: slot = global row, curve = b * C + c"""
        self.hint = np.zeros((rows, self.n_curves))
        """each row's last arc length on every curve [m] (projection warm start)"""
        self.hinted = np.zeros(rows, dtype=bool)
        self.target = np.full(rows, -1, dtype=np.int64)
        """each row's last target curve (local index), -1 none"""
        self.last_obs = (np.zeros((rows, task.layout.size), dtype=np.float32) if keep_obs
                         else None)
        """each row's last observation (None unless `keep_obs`)"""
        self._builtin = task.builtin_rows() if self.n_curves == 1 else None
        """(low, high, weights) for the fused phases after the bus (`_fused`), None: the task's
        own `observe` and `reward` one phase at a time"""
        curve = self.curves[0]
        self._fused_tracks = (self._builtin is not None and curve.trackable
                              and not curve.profiled)
        """the fused call projects on idle-bus steps (one trackable curve without a speed
        profile, which would need u before the call)"""
        self._scratch: fused.Scratch | None = None
        self._one_arena = np.array([0, -1], dtype=np.int64)
        """`_starts_of`'s last starts (no rows yet: -1)"""
        if self._builtin is not None:
            low, high, weights = self._builtin
            self._fused_static = (
                self.lengths, self._preview, *self.curves[0].track_args(),
                int(cfg.n_neighbours), float(cfg.sensing_radius), task.layout.n_curves, low,
                high, weights, float(cfg.robot.max_speed))
            """`fused.after_bus`'s arguments that stay (arrays written in place only)"""

    # ------------------------------------------------------------------ memory
    def joined(self, rows: NDArray[np.int64]) -> None:
        """Robots put into `rows` now: their projections start with a global search."""
        self.hinted[rows] = False

    def restart(self, arenas: NDArray[np.int64]) -> None:
        """Arenas start a new episode: their rows forget everything (bus state included)."""
        rows = (np.asarray(arenas, dtype=np.int64)[:, None] * self.n_slots
                + np.arange(self.n_slots)).reshape(-1)
        self.hint[rows] = 0.0
        self.hinted[rows] = False
        self.target[rows] = -1
        if self.last_obs is not None:
            self.last_obs[rows] = 0.0
        self.bus.restart(arenas)

    def assigned_local(self, rows: NDArray[np.int64]) -> NDArray[np.int64]:
        """(n,) the curve (local index) each of global `rows` is admitted to, -1 none."""
        a = self.bus.assigned[rows]
        if self.n_arenas == 1:  # local = global (and -1 stays -1)
            return a
        return np.where(a >= 0, a - (rows // self.n_slots) * self.n_curves, -1)

    def refused_local(self, rows: NDArray[np.int64]) -> NDArray[np.bool_]:
        """(n, C) each of global `rows` was refused by that curve (local indices, as the bus
        keeps them)."""
        return self.bus.refused[rows]

    # ------------------------------------------------------------------ phases
    def observe(self, m: Measured, cycle: int,
                acted: tuple[NDArray[np.int64], DecodedActions] | None,
                only: NDArray[np.int64] | None = None) -> Observed:
        """Measure, communicate, observe and reward every row of `m` at control step `cycle`;
        `acted` = (global rows, DecodedActions with local uids) of this step's actors.

        Only a step (`acted` given) sends and delivers messages; without it (an episode's
        start, robots added) the inboxes are empty. The rows' memory (hints, targets, last
        observations, if kept) is updated for every row, or for the global rows `only` if
        given."""
        cfg = self.cfg
        S, C = self.n_slots, self.n_curves
        n = m.slot.size
        pos, head, vel = m.position, m.heading, m.velocity
        if self.n_arenas == 1:  # global rows = slots: no offsets
            base = curve_base = None
            shifted = False
            rows = m.slot
            starts = self._one_arena if self._one_arena[1] == n else self._starts_of(n)
        else:
            base = m.arena * S  # (n,) the arena's first global row
            shifted = bool(base.any())
            rows = base + m.slot if shifted else m.slot
            curve_base = m.arena * C
            starts = np.searchsorted(m.arena, np.arange(self.n_arenas + 1)).astype(np.int64)
        run = _run_of(rows)  # the rows as a slice where they are one run: views, not gathers
        if acted is not None and (acted[0] is rows or (acted[0].shape == rows.shape
                                                       and bool((acted[0] == rows).all()))):
            dec = acted[1]  # every alive robot acted, in row order: nothing to scatter
        elif acted is not None:
            row_of = np.full(self.n_arenas * S, -1, dtype=np.int64)
            row_of[rows] = np.arange(n)
            ar = row_of[acted[0]]
            keep = ar >= 0
            dec = _scatter_decoded(_default_decoded(n), ar[keep], acted[1], keep)
        else:
            dec = _default_decoded(n)
        # a step in which the bus is idle needs no projection before it: the fused call
        # projects then (`hint` the rows' hints), else the projection comes first
        comm = None if acted is None else self.bus.idle(cycle, n, dec.msg_type)
        hint = None if comm is None else self._fused_hint(run)
        if hint is not None:  # into the fused call's held rows (and their (n, 1) views)
            u, dist, point, tangent, u_all, d_all, pt_all = self._scratch_for(n).projection
        elif C == 1:  # the target is curve 0: its projection, and (n, 1) views where asked
            u, dist, point, tangent = self._project_one(rows, pos, run)
            u_all, d_all, pt_all = u[:, None], dist[:, None], point[:, None]
        else:
            u_all, d_all, pt_all, tg_all = self._project_all(rows, pos, run)
        if C == 1:  # `targets.choose` has only curve 0 to give, and admission only curve 0
            pre = np.zeros(n, dtype=np.int64)
        else:
            pre = targets.choose(dec.target, C, self.assigned_local(rows), self.target[rows],
                                 d_all)
        if acted is None:  # nothing sent: empty inboxes (messages in flight arrive next step)
            comm = CommsStep(inbox=np.zeros((n, cfg.n_inbox, 7), dtype=np.float32),
                             sent=np.zeros(n, dtype=np.int64), links=np.zeros((0, 3), dtype=np.int64))
        elif comm is None:  # the bus is not idle: it sends and delivers
            comm = self.bus.step(cycle, rows, pos, _uids_global(dec, base, cfg.protocol)
                                 if shifted else dec,
                                 pre + curve_base if shifted else pre,
                                 d_all[:, 0] if C == 1 else d_all[np.arange(n), pre])
            if shifted:
                _inbox_local(comm.inbox, base, cfg.protocol)
        assigned = self.assigned_local(rows)
        target = pre if C == 1 else np.where(assigned >= 0, assigned, pre)
        joined = slice(None) if only is None else np.isin(rows, only)
        mem = run if only is None else rows[joined]  # the memory rows written
        if self._builtin is not None:  # one curve, the task's own rows: one compiled call
            out = self._fused(m, rows, run, starts, target, assigned, u, dist, point, tangent,
                              d_all, pt_all, comm, hint, mem, joined)
            self._remember(mem, joined, u_all, target)
            return out
        self._remember(mem, joined, u_all, target)
        if C > 1:
            u, dist, point, tangent = targets.on_target(target, u_all, d_all, pt_all, tg_all)
        if C == 1:  # every robot on the one curve: no masks
            curvature, preview = self.curves[0].curvature_and_points(u, self._preview)
            desired = self._desired_one_curve(u)
        else:
            curvature = np.zeros(n)
            speed_scale = np.ones(n)
            preview = np.zeros((n, self._preview.size, 2))
            for ci, curve in enumerate(self.curves):
                sel = target == ci
                if sel.all():
                    sel = slice(None)  # every robot on this curve: views, not masked copies
                elif not sel.any():
                    continue
                curvature[sel], preview[sel] = curve.curvature_and_points(u[sel], self._preview)
                speed_scale[sel] = curve.speed_scale(u[sel])
            desired = cfg.desired_speed * speed_scale
        admitted = assigned >= 0
        ring_uid, ring_gap = neighbours.ring_rows_grouped(target, u, admitted, self.lengths,
                                                          m.slot, starts)
        nb_rows = neighbours.nearest_grouped(np.ascontiguousarray(pos, dtype=np.float64),
                                             starts, cfg.n_neighbours, cfg.sensing_radius)
        spacing = self.spacings[target]
        field_f, field_grad = field_at(self.fields, target, pos)
        inp = observations.ObsInputs(
            uid=m.slot, position=pos, heading=head, velocity=vel,
            angular_velocity=m.angular_velocity, target=target, assigned=assigned,
            distance=dist, point=point, tangent=tangent, curvature=curvature,
            desired_speed=desired, spacing=spacing, ring_gap=ring_gap,
            ring_uid=ring_uid, preview=preview, neighbour_rows=nb_rows, curve_distance=d_all,
            curve_point=pt_all, refused=self.refused_local(rows), inbox=comm.inbox,
            implicit_f=field_f, implicit_grad=field_grad,
        )
        obs = self.task.observe(inp)
        if self.last_obs is not None:
            self.last_obs[mem] = obs[joined]
        along, contacts, sent = np.empty(n), np.empty(n), np.empty(n)
        has_ring, on_assigned = np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_)
        rewards.reward_rows(vel, tangent, ring_uid, admitted, target, assigned, m.robot_contacts,
                            m.wall_contacts, comm.sent, along, has_ring, on_assigned, contacts,
                            sent)
        total, term_arr = self.task.reward(rewards.RewardInputs(
            admitted=on_assigned, distance=dist, spacing=spacing, ring_gap=ring_gap,
            has_ring=has_ring, along_speed=along, desired_speed=desired,
            max_speed=cfg.robot.max_speed, contacts=contacts, sent=sent))
        return Observed(rows=rows, obs=obs, reward=total, terms=term_arr, target=target,
                        assigned=assigned, u=u, distance=dist, along_speed=along,
                        desired_speed=desired, ring_gap=ring_gap, has_ring=has_ring,
                        sent=comm.sent, robot_contacts=m.robot_contacts,
                        wall_contacts=m.wall_contacts, links=comm.links)

    def _starts_of(self, n: int) -> NDArray[np.int64]:
        """The group starts (0, n) of one arena's n rows, held (read only) until n changes."""
        starts = np.array([0, n], dtype=np.int64)
        starts.flags.writeable = False
        self._one_arena = starts
        return starts

    def _desired_one_curve(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n,) desired speed [m/s] at arc lengths `u` (n,) [m] on the one curve."""
        curve = self.curves[0]
        if curve.profiled:
            return self.cfg.desired_speed * curve.speed_scale(u)
        desired = np.empty(u.shape[0])  # v_d * 1.0 = v_d (filled: faster than np.full)
        desired.fill(self.cfg.desired_speed)
        return desired

    def _scratch_for(self, n: int) -> fused.Scratch:
        """The fused call's scratch for n rows, held until n changes."""
        sc = self._scratch
        if sc is None or sc.n != n:
            sc = self._scratch = fused.Scratch(n, self._preview.size, self.cfg.n_neighbours,
                                               self.n_curves, self.spacings[0],
                                               len(rewards.TERMS))
        return sc

    def _fused_hint(self, run: slice | NDArray[np.int64]) -> NDArray[np.float64] | None:
        """The hints (n,) [m] of the rows `run` if the fused call can project them itself
        (`_fused_tracks`, every row hinted), else None."""
        if not self._fused_tracks:
            return None
        return self.hint[run, 0] if self._hinted(run)[1] else None

    def _remember(self, mem: slice | NDArray[np.int64], joined: slice | NDArray[np.bool_],
                  u_all: NDArray[np.float64], target: NDArray[np.int64]) -> None:
        """The memory of rows `mem` (`joined` of this step's rows): their projections'
        arc lengths `u_all` (n, C) [m] as the next step's hints, and their targets."""
        self.hint[mem], self.hinted[mem], self.target[mem] = u_all[joined], True, target[joined]

    def _fused(self, m: Measured, rows: NDArray[np.int64], run: slice | NDArray[np.int64],
               starts: NDArray[np.int64], target: NDArray[np.int64], assigned: NDArray[np.int64],
               u: NDArray, dist: NDArray, point: NDArray, tangent: NDArray, d_all: NDArray,
               pt_all: NDArray, comm: CommsStep, hint: NDArray[np.float64] | None,
               mem: slice | NDArray[np.int64], joined: slice | NDArray[np.bool_]) -> Observed:
        """`observe` from the projection onto the target curve on, for one curve and the
        task's built-in observation and reward (`CurveTask.builtin_rows`): the same kernels
        in one `fused.after_bus` call, the same `Observed`. With `hint` (the bus idle) the
        call projects first, into `u` ... `tangent` (and their views `d_all`, `pt_all`)."""
        n = rows.size
        sc = self._scratch_for(n)
        pos = np.ascontiguousarray(m.position, dtype=np.float64)
        if sc.desired is None:  # (`hint` given: not profiled, so `u` is not read)
            desired = self._desired_one_curve(u)
            if not self.curves[0].profiled:  # v_d in every row, every step: held, read only
                desired.flags.writeable = False
                sc.desired = desired
        else:
            desired = sc.desired
        if self.fields[0] is None:  # `field_at`'s zeros, held
            field_f, field_grad = sc.field_f, sc.field_grad
        else:
            field_f, field_grad = field_at(self.fields, target, pos)
        obs = np.empty((n, self._builtin[0].shape[0]), dtype=np.float32)
        if isinstance(joined, slice):  # a step's or a reset's rows: the held results
            along, ring_gap, has_ring, total, terms = sc.results
        else:  # `add_robots`: the last step's record, built when read, may hold the held ones
            along, ring_gap, total = np.empty(n), np.empty((n, 2)), np.empty(n)
            has_ring = np.empty(n, dtype=np.bool_)
            terms = np.empty((len(rewards.TERMS), n))
        args = (m.slot, pos, m.heading, m.velocity, m.angular_velocity, target, assigned, u, dist,
                point, tangent, d_all, pt_all, desired, sc.spacing, self.bus.refused, rows,
                comm.inbox, field_f, field_grad, m.robot_contacts, m.wall_contacts, comm.sent,
                starts, *self._fused_static, *sc.arrays, obs, along, ring_gap, has_ring, total,
                terms)
        if hint is not None and not fused.after_bus(True, hint, *args):
            # a position or hint is not finite: the projection's own checks raise, naming it
            for arr, got in zip((u, dist, point, tangent), self._project_one(rows, pos, run)):
                arr[...] = got
            hint = None
        if hint is None:
            fused.after_bus(False, u, *args)  # `u` stands in for the hints it does not read
        obs = self.task.shaped(obs)
        if self.last_obs is not None:
            self.last_obs[mem] = obs if isinstance(joined, slice) else obs[joined]
        # in the fields' order (positional: a third of the keywords' time at 16 fields)
        return Observed(rows, obs, total, terms, target, assigned, u, dist, along, desired,
                        ring_gap, has_ring, comm.sent, m.robot_contacts, m.wall_contacts,
                        comm.links, sc.info_floats if u.base is sc.info_floats
                        and terms.base is sc.info_floats else None)

    def _project_one(self, rows: NDArray[np.int64], pos: NDArray,
                     run: slice | NDArray[np.int64]):
        """`_project_all` for one curve, as (n,) and (n, 2) arrays: u, distance, point,
        tangent."""
        return self._project_curve(self.curves[0], 0, rows, pos, *self._hinted(run), run)

    def _hinted(self, run: slice | NDArray[np.int64]) -> tuple[NDArray[np.bool_], bool]:
        """Which of the rows `run` have a hint, and whether all of them do."""
        hinted = self.hinted[run]
        return hinted, np.count_nonzero(hinted) == hinted.size  # a third of `.all()`'s time

    def _project_all(self, rows: NDArray[np.int64], pos: NDArray,
                     run: slice | NDArray[np.int64]):
        """Projection of every row onto every curve (C > 1), warm-started from the last
        step's u (`hint`, which `observe` updates): u (n, C), distance (n, C), point (n, C, 2),
        tangent (n, C, 2). `run`: `rows` as `_run_of` gives them."""
        hinted, every = self._hinted(run)
        n, C = rows.size, self.n_curves
        out = (np.empty((n, C)), np.empty((n, C)), np.empty((n, C, 2)), np.empty((n, C, 2)))
        for ci, curve in enumerate(self.curves):
            for arr, col in zip(out, self._project_curve(curve, ci, rows, pos, hinted, every)):
                arr[:, ci] = col
        return out

    def _project_curve(self, curve: Curve, ci: int, rows: NDArray[np.int64], pos: NDArray,
                       hinted: NDArray[np.bool_], every: bool,
                       run: slice | NDArray[np.int64] | None = None
                       ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """(u, distance, point, tangent) of every row on curve `ci`: rows with a hint tracked
        from their last u, the others (joiners, an episode's first step) by the global search
        (`every`: all rows are hinted). `run`: `rows` as one slice, if they are and the hint
        column is contiguous there (one curve), read as a view."""
        if every:
            return curve.track(pos, self.hint[run, ci] if isinstance(run, slice)
                               else self.hint[rows, ci])
        fresh = curve.project(pos[~hinted])
        if not hinted.any():
            return fresh.u, fresh.distance, fresh.point, fresh.tangent
        n = rows.size
        out = (np.empty(n), np.empty(n), np.empty((n, 2)), np.empty((n, 2)))
        tracked = curve.track(pos[hinted], self.hint[rows[hinted], ci])
        for arr, t, f in zip(out, tracked, (fresh.u, fresh.distance, fresh.point, fresh.tangent)):
            arr[hinted], arr[~hinted] = t, f
        return out


def _run_of(rows: NDArray[np.int64]) -> slice | NDArray[np.int64]:
    """`rows` (ascending, distinct) as a slice where they are one run (every slot of some
    arenas alive): writing through a slice is a block copy, through an index a scatter."""
    n = rows.size
    if n:
        first, last = int(rows[0]), int(rows[-1])  # Python ints: cheaper than numpy scalars
        if last - first + 1 == n:
            return slice(first, last + 1)
    return rows


def _uids_global(dec: DecodedActions, base: NDArray[np.int64], protocol: str) -> DecodedActions:
    """`dec` with the uids it names (local slots) as global rows (`base` (n,): each row's
    arena's first row); -1 (none) and counts stay as they are."""
    names_j = uid_j_names_robot(dec.msg_type, dec.b0, dec.b1, protocol) & (dec.uid_j >= 0)
    return replace(dec, to=np.where(dec.to >= 0, dec.to + base, dec.to),
                   uid_k=np.where(dec.uid_k >= 0, dec.uid_k + base, dec.uid_k),
                   uid_j=np.where(names_j, dec.uid_j + base, dec.uid_j))


def _inbox_local(inbox: NDArray[np.float32], base: NDArray[np.int64], protocol: str) -> None:
    """Turn the global rows the delivered messages in `inbox` (n, K, 7) name back into local
    slots, in place (sender, uid_k, and uid_j where it names a robot)."""
    _shift_inbox(inbox, base.astype(np.float32), _names_j_table(protocol))


@cache
def _names_j_table(protocol: str) -> NDArray[np.bool_]:
    """(message type, b0, b1) whether such a message's uid_j names a robot, made once per
    protocol from `uid_j_names_robot`."""
    bits = np.array([False, True])
    kinds, b0, b1 = (a.ravel() for a in np.meshgrid(np.arange(len(MsgType)), bits, bits,
                                                    indexing="ij"))
    table = uid_j_names_robot(kinds, b0, b1, protocol).reshape(len(MsgType), 2, 2)
    table.flags.writeable = False
    return table


@numba.njit(cache=True)
def _shift_inbox(inbox, base, names_j):  # pragma: no cover
    """`_inbox_local` for float32 `base` (n,) and `names_j` (message type, b0, b1): whether
    such a message's uid_j names a robot. Fields of absent messages are left as they are."""
    zero = np.float32(0.0)
    for i in range(inbox.shape[0]):
        b = base[i]
        for k in range(inbox.shape[1]):
            if not inbox[i, k, 0] > zero:
                continue
            kind = int(np.rint(inbox[i, k, 1]))
            inbox[i, k, 2] -= b
            if inbox[i, k, 3] >= zero:
                inbox[i, k, 3] -= b
            b0, b1 = inbox[i, k, 5] > zero, inbox[i, k, 6] > zero
            if (0 <= kind < names_j.shape[0] and names_j[kind, int(b0), int(b1)]
                    and inbox[i, k, 4] >= zero):
                inbox[i, k, 4] -= b


def _default_decoded(n: int) -> DecodedActions:
    """Decoded 'do nothing' actions for n robots (joiners act from the next step on)."""
    z = np.zeros(n, dtype=np.int64)
    f = np.zeros(n, dtype=bool)
    return DecodedActions(motion=np.zeros((n, 2)), target=z - 1, msg_type=z + int(MsgType.NONE),
                          to=z - 1, uid_k=z - 1, uid_j=z - 1, b0=f, b1=f.copy())


def _scatter_decoded(base: DecodedActions, rows: NDArray, dec: DecodedActions,
                     keep: NDArray) -> DecodedActions:
    """`base` with rows `rows` replaced by the kept entries of `dec`."""
    out = {}
    for name in base.__dataclass_fields__:
        arr = getattr(base, name).copy()
        arr[rows] = getattr(dec, name)[keep]
        out[name] = arr
    return DecodedActions(**out)
