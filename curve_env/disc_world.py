"""The disc physics backend: `physics.World`'s interface on the numba rigid-disc solver.

Description
-----------
`DiscWorld` is what `CurveTrackingEnv(physics="disc")` steps instead of the pymunk
`physics.World`: the same constructor arguments, slot semantics (`add`, `remove`, `slots`),
stepping (`step`, `step_live`: unicycle (v [m/s], omega [rad/s]) scaled into the wheel limits,
holonomic (ax, ay) [m/s^2] with the norm clipped at `robot.max_accel`), state records
(`physics.WorldState`, `physics.LiveState`, headings wrapped to [-pi, pi)) and contact
counters (distinct robots and walls touched per control step). The argument, slot, pose and
command checks are `physics`' own functions, so the same bad input raises the same
`ValueError`. The motion is `curve_env.disc.control_step`.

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

import numpy as np
from numpy.typing import ArrayLike, NDArray

from curve_env.disc import Buffers, drive_params
from curve_env.physics import (
    LiveState,
    WorldState,
    alive_rows,
    check_commands,
    check_live_commands,
    check_new_robots,
    check_slots,
    check_world_args,
    holonomic_dv,
    world_state,
)
from curve_env.robot import RobotParams, wheel_limit

_FIELDS = 6
"""columns of a robot record: angle [rad], x, y [m], vx, vy [m/s], w [rad/s] (pymunk.batch's
order, so `physics.alive_rows` reads them)"""


class DiscWorld:
    """Disc robots in a walled arena on the numba disc solver; see the module docstring.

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
        n_slots, (width, height), control_dt, substeps = check_world_args(
            robot, n_slots, arena, control_dt, substeps, actuation)
        self.robot = robot
        self.n_slots = n_slots
        self.arena = (width, height)
        self.control_dt = control_dt
        self.substeps = substeps
        self.dt = control_dt / substeps
        self.actuation = actuation
        self._phys = drive_params(width, height, self.dt, actuation == "holonomic",
                                  robot.max_accel, robot.holonomic_max_speed)
        self._buffers = Buffers(n_slots)
        self._open = True
        self._slots = np.zeros(0, dtype=np.int64)
        self._rec = np.zeros((0, _FIELDS))
        self._rows = np.zeros(0, dtype=np.int64)
        self._robot_contacts = np.zeros(n_slots, dtype=np.int64)
        self._wall_contacts = np.zeros(n_slots, dtype=np.int64)
        self._rc = np.zeros(0, dtype=np.int64)
        self._wc = np.zeros(0, dtype=np.int64)

    # ------------------------------------------------------------------ structure

    def _check_open(self) -> None:
        if not self._open:
            raise RuntimeError("World is closed")

    def _occupied(self) -> NDArray[np.bool_]:
        occupied = np.zeros(self.n_slots, dtype=bool)
        occupied[self._slots] = True
        return occupied

    def _set_rows(self, slots: NDArray[np.int64], rec: NDArray[np.float64],
                  drive: NDArray[np.float64]) -> None:
        """Rows of the robots in `slots` from their records and holonomic drive state (warm
        starts: kept for robots that stay, as pymunk keeps a joint's impulse), in slot order."""
        order = np.argsort(slots, kind="stable")
        self._slots = slots[order]
        self._rec = np.ascontiguousarray(rec[order])
        n = self._slots.size
        self._buffers.drive[:] = 0.0
        self._buffers.drive[:n] = drive[order]
        self._rows = np.arange(n, dtype=np.int64)
        self._rc = np.zeros(n, dtype=np.int64)
        self._wc = np.zeros(n, dtype=np.int64)

    def add(self, slots: ArrayLike, positions: ArrayLike, headings: ArrayLike) -> None:
        """Put robots at rest into empty `slots` (k,) at `positions` (k, 2) [m], `headings`
        (k,) [rad]; the checks and errors of `physics.World.add`."""
        self._check_open()
        slots = check_slots(slots, self._occupied(), alive=False)
        pos, head = check_new_robots(slots, positions, headings, self.robot.radius, self.arena,
                                     self.live().position)
        new = np.zeros((slots.size, _FIELDS))
        new[:, 0], new[:, 1:3] = head, pos
        n = self._slots.size
        self._set_rows(np.concatenate([self._slots, slots]), np.concatenate([self._rec, new]),
                       np.concatenate([self._buffers.drive[:n], np.zeros((slots.size, 5))]))

    def remove(self, slots: ArrayLike) -> None:
        """Take the robots in occupied `slots` (k,) out of the world."""
        self._check_open()
        slots = check_slots(slots, self._occupied(), alive=True)
        keep = ~np.isin(self._slots, slots)
        self._robot_contacts[slots] = 0
        self._wall_contacts[slots] = 0
        self._set_rows(self._slots[keep], self._rec[keep],
                       self._buffers.drive[: self._slots.size][keep])

    @property
    def slots(self) -> NDArray[np.int64]:
        """(n,) the occupied slots, ascending (a copy)."""
        return self._slots.copy()

    # ------------------------------------------------------------------ stepping

    def step(self, commands: ArrayLike) -> None:
        """Advance one control step with `commands` (n_slots, 2) held for all substeps (units
        and checks of `physics.World.step`; rows of empty slots are ignored)."""
        self._check_open()
        self.step_live(check_commands(commands, self.n_slots, self._slots))

    def step_live(self, live: NDArray[np.float64]) -> None:
        """`step` with commands (n, 2) for the occupied slots only, in `slots` order."""
        self._check_open()
        live = check_live_commands(live, self._slots)
        if self.actuation == "unicycle":
            v, omega = wheel_limit(live[:, 0], live[:, 1], self.robot)
            cmd = np.stack((v, omega), axis=1)
        else:
            cmd = holonomic_dv(live, self.robot, self.dt)
        rec = self._rec
        self._buffers.step(self.substeps, self.robot.radius, self._phys, rec[:, 1:3], rec[:, 0],
                           rec[:, 3:5], rec[:, 5], cmd, self._rc, self._wc)
        self._robot_contacts[self._slots] = self._rc
        self._wall_contacts[self._slots] = self._wc

    # ------------------------------------------------------------------ reading

    def state(self) -> WorldState:
        """Fresh arrays over all slots (see `physics.WorldState`)."""
        return world_state(self.live(), self.n_slots, self._robot_contacts, self._wall_contacts)

    def live(self) -> LiveState:
        """The live robots' state, rows in slot order (see `physics.LiveState`)."""
        slots = self._slots.copy()
        pos, head, vel, angvel = alive_rows(self._rec, self._rows)
        return LiveState(slots=slots, position=pos, heading=head, velocity=vel,
                         angular_velocity=angvel, robot_contacts=self._robot_contacts[slots],
                         wall_contacts=self._wall_contacts[slots])

    def close(self) -> None:
        """Drop every robot; idempotent. Afterwards `state()` reports no robots."""
        self._open = False
        self._set_rows(np.zeros(0, dtype=np.int64), np.zeros((0, _FIELDS)), np.zeros((0, 5)))
        self._robot_contacts[:] = 0
        self._wall_contacts[:] = 0
