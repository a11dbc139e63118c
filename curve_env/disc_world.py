"""The disc physics backend: B arenas on the numba disc solver, and `physics.World`'s interface.

Description
-----------
`DiscStack` holds B arenas x S robot slots as arrays (one record per slot) and steps every
arena's live robots in one compiled call (`curve_env.disc.arena_steps`); it is what the batched
env steps for `physics="disc"`, with `worlds.WorldStack`'s interface (arena-indexed `add`,
`remove`, `restart`, `slots`, `positions`, `step` over the live rows, `live` as
`pipeline.Measured`). Each arena gives bitwise what it gives alone.

`DiscWorld` is DiscStack's B = 1 view and what `CurveTrackingEnv(physics="disc")` steps
instead of the pymunk `physics.World`: the same constructor arguments, slot semantics (`add`, `remove`, `slots`),
stepping (`step`, `step_live`: unicycle (v [m/s], omega [rad/s]) scaled into the wheel limits,
holonomic (ax, ay) [m/s^2] with the norm clipped at `robot.max_accel`), state records
(`physics.WorldState`, `physics.LiveState`, headings wrapped to [-pi, pi)) and contact
counters (distinct robots and walls touched per control step). The argument, slot, pose and
command checks are `physics`' own functions, so the same bad input raises the same
`ValueError`. The motion is `curve_env.disc.control_step`, one call of it per arena inside
`disc.arena_steps`.

Against the pymunk world: without contacts the motion is the same operation for operation
(tests/test_disc_backend.py: trajectories equal to within 1e-9 m, unicycle and holonomic).
Contacts are another solver (position projection plus speculative velocity contacts; pymunk
solves joints and contacts together with a 0.5 mm slop and friction torques) and count a pair
once its gap is below `disc.CONTACT_TOLERANCE` (pymunk: once shapes overlap). So in contact
the two drift apart: over 3 s of the tested two-robot contacts by at most 0.5 mm (pymunk's
slop), 1.35 mm for a unicycle robot turning into a wall; robots jammed in a crowd diverge like
any two contact solvers (contacts are chaotic), so there only the outcomes compare (the tests
compare the reference controller's admissions).

Limits: the Verlet list is rebuilt every control step by an all-pairs scan, O(n^2) in the
robots alive. Measured (`python -m benchmarks.physics_bench --physics disc`, unicycle): a
control step of 10 / 100 / 1000 robots takes 0.1 / 0.2 / 2.3 ms (pymunk: 0.6 / 3.4 / 15.6 ms);
beyond 1000 robots it is not measured.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from curve_env.disc import Buffers, arena_steps, drive_params
from curve_env.physics import (
    LiveState,
    WorldState,
    _alive_rows_into,
    _all_finite,
    alive_rows,
    check_commands,
    check_live_commands,
    check_motion,
    check_new_robots,
    check_slots,
    check_world_args,
    holonomic_dv,
    overlapping,
    pose_faults,
    world_state,
)
from curve_env.pipeline import Measured
from curve_env.robot import (
    RobotParams,
    _unicycle_commands,
    _wheel_limit_rows,
    drive_commands,
    wheel_limit_rows,
)

_FIELDS = 6
"""columns of a robot record: angle [rad], x, y [m], vx, vy [m/s], w [rad/s] (pymunk.batch's
order, so `physics.alive_rows` reads them)"""
_DRIVE = 5
"""columns of a robot's holonomic drive state (`disc.control_step`'s `drive`)"""


class DiscStack:
    """B arenas of S slots on the disc solver; see the module docstring.

    Arguments are those of `physics.World` (robot, n_slots = S, arena [m], control_dt [s],
    substeps, actuation), validated by the same function, and n_arenas = B >= 1. Global slot
    b * S + s is arena b's slot s; the live robots' rows are arena-major, slots ascending.
    """

    def __init__(
        self,
        robot: RobotParams,
        *,
        n_arenas: int,
        n_slots: int,
        arena: tuple[float, float] = (2.0, 1.5),
        control_dt: float = 0.05,
        substeps: int = 16,
        actuation: str = "unicycle",
    ) -> None:
        n_slots, (width, height), control_dt, substeps = check_world_args(
            robot, n_slots, arena, control_dt, substeps, actuation)
        if isinstance(n_arenas, bool) or not isinstance(n_arenas, (int, np.integer)) or n_arenas < 1:
            raise ValueError(f"n_arenas must be an integer >= 1, got {n_arenas!r}")
        self.robot = robot
        self.n_arenas = int(n_arenas)
        self.n_slots = n_slots
        self.arena = (width, height)
        self.control_dt = control_dt
        self.substeps = substeps
        self.dt = control_dt / substeps
        self.actuation = actuation
        self._phys = drive_params(width, height, self.dt, actuation == "holonomic",
                                  robot.max_accel, robot.holonomic_max_speed)
        m = self.n_arenas * n_slots
        self._buffers = Buffers(n_slots)
        """the kernel's work arrays, for one arena at a time"""
        self._rec = np.zeros((m, _FIELDS))
        self._drive = np.zeros((m, _DRIVE))
        self._occupied = np.zeros(m, dtype=bool)
        self._robot_contacts = np.zeros(m, dtype=np.int64)
        self._wall_contacts = np.zeros(m, dtype=np.int64)
        self._rows: NDArray[np.int64] | None = None  # the live global slots, None: stale
        self._starts = np.zeros(self.n_arenas + 1, dtype=np.int64)
        self._arena_of = self._slot_of = np.zeros(0, dtype=np.int64)  # of each live row
        self._cmd = np.empty((0, 2))
        """`drive_unicycle`'s commands (n, 2), held while n stays"""

    # ------------------------------------------------------------------ structure

    def _arena_slots(self, b: int) -> slice:
        return slice(b * self.n_slots, (b + 1) * self.n_slots)

    def _live_rows(self) -> NDArray[np.int64]:
        """(n,) the live global slots, ascending; arena b's are rows[starts[b]:starts[b + 1]]."""
        if self._rows is None:
            rows = np.flatnonzero(self._occupied)
            self._starts = np.searchsorted(rows, np.arange(self.n_arenas + 1)
                                           * self.n_slots).astype(np.int64)
            self._arena_of, self._slot_of = np.divmod(rows, self.n_slots)
            self._rows = rows
        return self._rows

    def restart(self, b: int) -> None:
        """Arena b empty again, its contact counters zero."""
        self._empty(self._arena_slots(b))

    def _empty(self, slots: slice | NDArray[np.int64]) -> None:
        """No robot in the global `slots`, their contact counters zero."""
        self._occupied[slots] = False
        self._robot_contacts[slots] = 0
        self._wall_contacts[slots] = 0
        self._rows = None

    def slots(self, b: int) -> NDArray[np.int64]:
        """(n,) the occupied slots of arena b, ascending."""
        return np.flatnonzero(self._occupied[self._arena_slots(b)])

    def positions(self, b: int) -> NDArray[np.float64]:
        """(n, 2) [m] the positions of arena b's robots, slot order."""
        return self._rec[b * self.n_slots + self.slots(b), 1:3].copy()

    def add(self, b: int, slots: ArrayLike, positions: ArrayLike, headings: ArrayLike) -> None:
        """Robots at rest into arena b's empty `slots` (k,) at `positions` (k, 2) [m],
        `headings` (k,) [rad]; the checks and errors of `physics.World.add`."""
        slots = check_slots(slots, self._occupied[self._arena_slots(b)], alive=False)
        pos, head = check_new_robots(slots, positions, headings, self.robot.radius, self.arena,
                                     self.positions(b))
        rows = b * self.n_slots + slots
        self._rec[rows] = 0.0
        self._rec[rows, 0], self._rec[rows, 1:3] = head, pos
        self._drive[rows] = 0.0  # the warm start of a new robot's drive
        self._occupied[rows] = True
        self._rows = None

    def add_many(self, arenas: NDArray[np.int64], slots: NDArray[np.int64],
                 positions: NDArray[np.float64], headings: NDArray[np.float64]) -> bool:
        """`add` of robots into several arenas at once, bitwise `add` per arena: robot i into
        arena arenas[i]'s empty slot slots[i] at positions[i] (k, 2) [m], headings[i] (k,)
        [rad] (int64, float64 arrays). Returns False, adding nothing, where some check of
        `add` would fail (the caller then adds arena by arena, for `add`'s error)."""
        rows = arenas * self.n_slots + slots
        if self._add_faults(arenas, slots, rows, positions, headings):
            return False
        self._rec[rows] = 0.0
        self._rec[rows, 0], self._rec[rows, 1:3] = headings, positions
        self._drive[rows] = 0.0  # the warm start of a new robot's drive
        self._occupied[rows] = True
        self._rows = None
        return True

    def _add_faults(self, arenas: NDArray[np.int64], slots: NDArray[np.int64],
                    rows: NDArray[np.int64], positions: NDArray[np.float64],
                    headings: NDArray[np.float64]) -> bool:
        """Whether `add_many(arenas, slots, positions, headings)` (global `rows`) breaks a
        check of `add`: a slot out of range, twice or occupied, a pose not finite or not
        inside, or a robot overlapping a live or new robot of its arena."""
        S, k = self.n_slots, rows.size
        if k == 0:
            return False
        if (positions.shape != (k, 2) or headings.shape != (k,) or slots.min() < 0
                or slots.max() >= S or np.unique(rows).size != k or self._occupied[rows].any()):
            return True
        if pose_faults(positions, headings, self.robot.radius, self.arena).any():
            return True
        peers = arenas[:, None] * S + np.arange(S)  # (k, S) every slot of each robot's arena
        new_at = np.full(self._occupied.size, -1, dtype=np.int64)
        new_at[rows] = np.arange(k)
        new = new_at[peers]  # (k, S) the new robot in that slot, -1 none
        others = np.where((new >= 0)[..., None], positions[new], self._rec[peers, 1:3])
        valid = (self._occupied[peers] | (new >= 0)) & (peers != rows[:, None])
        return bool(overlapping(positions, others, valid, self.robot.radius).any())

    def remove(self, b: int, slots: ArrayLike) -> None:
        """Take the robots in arena b's occupied `slots` (k,) out."""
        slots = check_slots(slots, self._occupied[self._arena_slots(b)], alive=True)
        self._empty(b * self.n_slots + slots)

    def remove_many(self, arenas: NDArray[np.int64], slots: NDArray[np.int64]) -> None:
        """`remove` of the robots in arena arenas[i]'s occupied slot slots[i] (int64 arrays,
        an arena's slots in one run, arenas ascending); where a check of `remove` would fail
        the arenas go through `remove` one by one (the first faulty one raises its error)."""
        rows = arenas * self.n_slots + slots
        if rows.size and (slots.min() < 0 or slots.max() >= self.n_slots
                          or np.unique(rows).size != rows.size
                          or not self._occupied[rows].all()):
            for b in np.unique(arenas).tolist():
                self.remove(b, slots[arenas == b])
            return
        self._empty(rows)

    # ------------------------------------------------------------------ stepping

    def step(self, commands: ArrayLike) -> None:
        """Step every arena one control period with `commands` (n, 2) for the live robots,
        row order (units of `physics.World.step`: unicycle (v [m/s], omega [rad/s]) scaled
        into the wheel limits, holonomic (ax, ay) [m/s^2] with the norm clipped at
        `robot.max_accel`); a non-finite row raises ValueError naming its slot."""
        self._live_rows()  # the live rows, and `_slot_of` with them
        live = check_live_commands(commands, self._slot_of)
        if self.actuation == "unicycle":
            cmd = wheel_limit_rows(live, self.robot)
        else:
            cmd = holonomic_dv(live, self.robot, self.dt)
        self._step_arenas(cmd)

    def drive_unicycle(self, motion: NDArray[np.float64]) -> tuple[NDArray, ...]:
        """`step` with the commands of unicycle robots' normalised motion actions `motion`
        (n, 2) float64 of the live rows (`robot.drive_commands`), then those rows' fresh bodies
        (`_bodies`' fields), in one compiled call (`_drive_unicycle`), bitwise the same."""
        rows, robot, buf = self._live_rows(), self.robot, self._buffers
        n = rows.size
        cmd = self._cmd if self._cmd.shape[0] == n else np.empty((n, 2))  # the kernel's only
        self._cmd = cmd
        out = (np.empty((n, 2)), np.empty(n), np.empty((n, 2)), np.empty(n),
               np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64))
        first, which, _ = _drive_unicycle(
            motion, robot.max_speed, robot.max_omega, 0.5 * robot.axle_length, self.substeps,
            robot.radius, self._phys, self._rec, self._drive, rows, self._starts, cmd, buf.near,
            buf.cand, buf.hit, buf.log, buf.ref, buf.wbits, self._robot_contacts,
            self._wall_contacts, *out)
        if first < 0:  # a command is not finite: the check raises, naming its slot
            check_live_commands(cmd, self._slot_of)
        if which:  # a work array was short: grown, and the arenas from `first` stepped again
            self._step_arenas(cmd, first)
            out = self._bodies(rows)
        return out

    def _step_arenas(self, cmd: NDArray[np.float64], first: int = 0) -> None:
        """`Buffers.step_arenas` of the live rows with solver commands `cmd` (n, 2), from
        arena `first` on."""
        self._buffers.step_arenas(self.substeps, self.robot.radius, self._phys, self._rec,
                                  self._drive, self._live_rows(), self._starts, cmd,
                                  self._robot_contacts, self._wall_contacts, first)

    # ------------------------------------------------------------------ reading

    def live(self, arenas: NDArray[np.int64] | None = None) -> Measured:
        """The live robots of `arenas` (ascending; default all) as pipeline rows."""
        rows, arena, slot = self._live_rows(), self._arena_of.copy(), self._slot_of.copy()
        if arenas is not None:
            keep = np.isin(arena, np.asarray(arenas, dtype=np.int64))
            rows, arena, slot = rows[keep], arena[keep], slot[keep]
        return Measured(arena, slot, *self._bodies(rows))

    def _bodies(self, rows: NDArray[np.int64]) -> tuple[NDArray, ...]:
        """Fresh (position, heading, velocity, angular velocity, robot contacts, wall
        contacts) of the global slots `rows` (`physics._Bodies`' fields, in its order)."""
        pos, head, vel, angvel = alive_rows(self._rec, rows)
        return pos, head, vel, angvel, self._robot_contacts[rows], self._wall_contacts[rows]

    def close(self) -> None:
        """Every arena empty."""
        self._empty(slice(None))


class DiscWorld:
    """Disc robots in one walled arena: `DiscStack` with B = 1 behind `physics.World`'s
    interface; see the module docstring.

    Arguments are those of `physics.World` (robot, n_slots, arena [m], control_dt [s],
    substeps, actuation), validated by the same function; there is no `pymunk_path`.
    """

    def __init__(
        self,
        robot: RobotParams,
        *,
        n_slots: int,
        arena: tuple[float, float] = (2.0, 1.5),
        control_dt: float = 0.05,
        substeps: int = 16,
        actuation: str = "unicycle",
    ) -> None:
        self._stack = DiscStack(robot, n_arenas=1, n_slots=n_slots, arena=arena,
                                control_dt=control_dt, substeps=substeps, actuation=actuation)
        st = self._stack
        self.robot, self.n_slots, self.arena = st.robot, st.n_slots, st.arena
        self.control_dt, self.substeps, self.dt = st.control_dt, st.substeps, st.dt
        self.actuation = st.actuation
        self._open = True

    @property
    def _buffers(self) -> Buffers:
        """the solver's work arrays (a test swaps in small ones to exercise their growth)"""
        return self._stack._buffers

    @_buffers.setter
    def _buffers(self, buffers: Buffers) -> None:
        self._stack._buffers = buffers

    def _check_open(self) -> None:
        if not self._open:
            raise RuntimeError("World is closed")

    def add(self, slots: ArrayLike, positions: ArrayLike, headings: ArrayLike) -> None:
        """Put robots at rest into empty `slots` (k,) at `positions` (k, 2) [m], `headings`
        (k,) [rad]; the checks and errors of `physics.World.add`."""
        self._check_open()
        self._stack.add(0, slots, positions, headings)

    def remove(self, slots: ArrayLike) -> None:
        """Take the robots in occupied `slots` (k,) out of the world."""
        self._check_open()
        self._stack.remove(0, slots)

    @property
    def slots(self) -> NDArray[np.int64]:
        """(n,) the occupied slots, ascending (a copy)."""
        return self._stack.slots(0)

    def step(self, commands: ArrayLike) -> None:
        """Advance one control step with `commands` (n_slots, 2) held for all substeps (units
        and checks of `physics.World.step`; rows of empty slots are ignored)."""
        self._check_open()
        self.step_live(check_commands(commands, self.n_slots, self.slots))

    def step_live(self, live: NDArray[np.float64]) -> None:
        """`step` with commands (n, 2) for the occupied slots only, in `slots` order."""
        self._check_open()
        self._stack.step(live)

    def drive(self, motion: ArrayLike) -> LiveState:
        """`step_live` with the commands of normalised motion actions `motion` (n, 2) in
        [-1, 1] of the occupied slots (`robot.drive_commands`), then `live()`: unicycle in one
        compiled call (`DiscStack.drive_unicycle`), bitwise the same."""
        self._check_open()
        rows = self._stack._live_rows()  # arena 0: global slot = slot
        motion = check_motion(motion, rows.size)
        if self.actuation != "unicycle":
            self.step_live(drive_commands(motion, self.robot, self.actuation))
            return self.live()
        return LiveState(*self._stack.drive_unicycle(motion), slots=rows.copy())

    def state(self) -> WorldState:
        """Fresh arrays over all slots (see `physics.WorldState`)."""
        st = self._stack
        return world_state(self.live(), self.n_slots, st._robot_contacts, st._wall_contacts)

    def live(self) -> LiveState:
        """The live robots' state, rows in slot order (see `physics.LiveState`)."""
        rows = self._stack._live_rows()  # arena 0: global slot = slot
        return LiveState(*self._stack._bodies(rows), slots=rows.copy())

    def close(self) -> None:
        """Drop every robot; idempotent. Afterwards `state()` reports no robots."""
        self._open = False
        self._stack.close()


@numba.njit(cache=True)
def _drive_unicycle(motion, max_speed, max_omega, half_axle, substeps, radius, phys, rec, drive,
                    rows, starts, cmd, near, cand, hit, log, ref, wbits, robot_contacts,
                    wall_contacts, position, heading, velocity, angular_velocity, robot_out,
                    wall_out):  # pragma: no cover
    """`DiscStack.drive_unicycle`: the kernels of the calls it replaces, in their order:
    `drive_commands` into `cmd`, `check_live_commands`' finiteness test, `DiscStack.step`'s
    wheel limit (in place), `arena_steps`, then the live rows' bodies into `position` ..
    `wall_out`. Returns `arena_steps`' (first, which, size), or (-1, 0, 0) with nothing
    stepped if a command is not finite; the rows are filled only if which is 0."""
    _unicycle_commands(motion, max_speed, max_omega, half_axle, cmd)
    if not _all_finite(cmd):
        return -1, 0, 0
    _wheel_limit_rows(cmd, max_speed, half_axle, cmd)
    first, which, size = arena_steps(substeps, radius, phys, rec, drive, rows, starts, cmd, near,
                                     cand, hit, log, ref, wbits, robot_contacts, wall_contacts, 0)
    if which == 0:
        _alive_rows_into(rec, rows, position, heading, velocity, angular_velocity)
        for j in range(rows.shape[0]):
            robot_out[j] = robot_contacts[rows[j]]
            wall_out[j] = wall_contacts[rows[j]]
    return first, which, size
