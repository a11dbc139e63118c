"""The rigid-disc solver's compiled kernels: one control step of n disc robots in a walled arena.

Description
-----------
Called by `curve_env.disc_world.DiscStack` (B arenas in one call, `arena_steps`: the batched
env's `physics="disc"` backend and, with B = 1 as `DiscWorld`, the PettingZoo env's). Robots are
equal discs of radius r in [0, W] x [0, H]; the drive's force limits and the friction
coefficients are those of `curve_env.physics` (imported from there, not restated). Per
substep (dt = control_dt / substeps; the order of `curve_env.physics`' pymunk step):

1. Integrate: x += v dt, theta += w dt with the velocity of the previous substep (pymunk moves
   bodies before it solves velocities, so the first substep of a step moves with the previous
   command, here too).
2. Contacts: pairs closer than 2r + `BROAD_MARGIN` are collected (from a Verlet list of the
   pairs within 2r + `VERLET_SKIN`, built at the first substep of every control step by an
   all-pairs scan, O(n^2), and rebuilt once a robot has moved far enough to make it
   incomplete); a pair closer than 2r + `CONTACT_TOLERANCE`, or a robot that close to a wall,
   counts as a contact (distinct robots and distinct walls per robot and control step, like
   `physics.WorldState.robot_contacts` and `wall_contacts`). `POSITION_ITERATIONS` Gauss-Seidel
   passes (pairs in index order, then the walls) move each overlapping pair apart by half the
   overlap each along their centre line and clamp robots into [r, W - r] x [r, H - r];
   positions only, like pymunk's split impulse.
3. Drive, the semantics of the pymunk world's control bodies and joints:
   * unicycle (v [m/s], omega [rad/s], already within the wheel limits): target velocity
     v (cos phi, sin phi), phi = theta + omega dt / 2 (the middle of the next integration
     interval), turn rate omega; the velocity moves towards it by at most `DRIVE_ACCEL` dt
     (norm), the turn rate by at most `TURN_ACCEL` dt (the pivot's and the gear's max_force);
   * holonomic (dv = a dt [m/s], a already clipped at max_accel): target velocity the robot's
     velocity plus dv, its norm clamped at the speed limit; the velocity moves towards it by at
     most `HOLONOMIC_DRIVE_MARGIN` max_accel dt in all (an accumulated, clamped change, warm
     started with the last substep's, as pymunk's pivot joint); no turning (pymunk: infinite
     moment).
4. Velocity contacts: `VELOCITY_ITERATIONS` passes over the collected pairs (then the walls)
   remove approaching normal velocity beyond gap / dt (speculative contacts, equal masses,
   inelastic) and cut the sliding velocity by at most the friction coefficient times that
   normal change, so a robot pushing another shares its speed and a robot driven into a wall
   slides along it. A holonomic robot that touches a robot or a wall re-applies its drive
   after each pass, as pymunk solves its joint with its contacts: its drive holds its own
   velocity against a push with up to the drive's force (pymunk: two holonomic robots pushing
   each other with saturated drives keep their speed), and presses it into a wall (so the wall
   friction grows with the drive).

Loops run in a fixed order with fixed iteration counts: the same inputs give bitwise-identical
outputs. Without contacts this is the pymunk world's motion operation for operation (unicycle:
bitwise; holonomic: to about 1e-18 m/s, pymunk's mass round trip).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from curve_env.physics import (
    DRIVE_ACCEL,
    HOLONOMIC_DRIVE_MARGIN,
    ROBOT_ROBOT_FRICTION,
    ROBOT_WALL_FRICTION,
    TURN_ACCEL,
    holonomic_target,
)

__all__ = ["BROAD_MARGIN", "CONTACT_TOLERANCE", "DRIVE_ACCEL", "HOLONOMIC_DRIVE_MARGIN",
           "POSITION_ITERATIONS", "ROBOT_ROBOT_FRICTION", "ROBOT_WALL_FRICTION", "TURN_ACCEL",
           "VELOCITY_ITERATIONS", "VERLET_SKIN", "Buffers", "arena_steps", "control_step",
           "drive_params"]

BROAD_MARGIN = 0.005
"""pairs closer than 2r + this are checked for contact within a substep [m]"""
VERLET_SKIN = 0.025
"""pairs closer than 2r + this are listed once per control step (rebuilt if robots move far) [m]"""
CONTACT_TOLERANCE = 1e-5
"""a gap below this counts as a contact [m]"""
POSITION_ITERATIONS = 8
"""Gauss-Seidel passes of the overlap projection per substep"""
VELOCITY_ITERATIONS = 8
"""passes of the velocity contact solve per substep"""
_SHORT_NEAR, _SHORT_CAND, _SHORT_LOG = 1, 2, 3
"""`control_step`'s codes for a work array too small: near, cand and hit, log"""


def drive_params(width: float, height: float, dt: float, holonomic: bool, max_accel: float,
                 holonomic_max_speed: float) -> np.ndarray:
    """The `phys` vector of `control_step`: (W [m], H [m], dt [s], largest velocity change per
    substep [m/s], largest turn-rate change per substep [rad/s], speed limit [m/s], holonomic)."""
    dv_max = (HOLONOMIC_DRIVE_MARGIN * max_accel if holonomic else DRIVE_ACCEL) * dt
    return np.array([width, height, dt, dv_max, TURN_ACCEL * dt, holonomic_max_speed,
                     1.0 if holonomic else 0.0])


class Buffers:
    """Work arrays of `control_step` for up to n robots (grown as `arena_steps` needs)."""

    def __init__(self, n: int, pairs: int | None = None) -> None:
        cap = max(1, 8 * n if pairs is None else pairs)
        self.near = np.zeros((cap, 2), dtype=np.int64)
        self.cand = np.zeros((cap, 2), dtype=np.int64)
        self.hit = np.zeros(cap, dtype=np.uint8)
        self.log = np.zeros(cap, dtype=np.int64)
        self.ref = np.zeros((max(n, 1), 2))
        self.wbits = np.zeros(max(n, 1), dtype=np.uint8)

    def step_arenas(self, substeps, radius, phys, rec, drive, rows, starts, cmd, robot_contacts,
                    wall_contacts, first: int = 0) -> None:
        """`arena_steps` on these buffers (n: the most robots of one arena; `drive` is the
        caller's, per slot) from arena `first` on: where a work array is too small it is grown
        here and the arenas from the one that found it short stepped again (that one from its
        records)."""
        while True:
            first, which, size = arena_steps(
                substeps, radius, phys, rec, drive, rows, starts, cmd, self.near, self.cand,
                self.hit, self.log, self.ref, self.wbits, robot_contacts, wall_contacts, first)
            if which == 0:
                return
            if which == _SHORT_NEAR:
                self.near = _grown(self.near, size)
            elif which == _SHORT_CAND:
                self.hit = _grown(self.hit, size)
                self.cand = _grown(self.cand, size)
            else:
                self.log = _grown(self.log, size)


@numba.njit(cache=True)
def _grown(a, size):  # pragma: no cover
    """`a` copied into a larger array (first axis >= size, doubled at least)."""
    shape = (max(size, 2 * a.shape[0]),) + a.shape[1:]
    out = np.zeros(shape, dtype=a.dtype)
    out[: a.shape[0]] = a
    return out


@numba.njit(cache=True, inline="always")
def _towards_zero(v, dv):  # pragma: no cover
    """v moved towards 0 by dv >= 0, not past it."""
    if v > dv:
        return v - dv
    if v < -dv:
        return v + dv
    return 0.0


@numba.njit(cache=True)
def control_step(substeps, radius, phys, pos, ang, vel, angvel, cmd, near, cand, hit, log, ref,
                 wbits, drive, trig, robot_contacts, wall_contacts):  # pragma: no cover
    """One control step of `substeps` substeps of n robots (see the module docstring).

    pos (n, 2) [m], ang (n,) [rad], vel (n, 2) [m/s], angvel (n,) [rad/s] are advanced in
    place; cmd (n, 2): unicycle (v, omega) within the wheel limits, holonomic dv = a dt [m/s]
    with |a| <= max_accel; phys from `drive_params`. robot_contacts, wall_contacts (n,) get the
    distinct robots and walls each robot touched. Work arrays: `near` (a Verlet list of the
    pairs closer than 2r + `VERLET_SKIN` when built at positions `ref`; it holds every pair
    closer than 2r + `BROAD_MARGIN` until some robot has moved (VERLET_SKIN - BROAD_MARGIN) / 2
    from `ref`, when it is rebuilt), `cand` (the pairs closer than 2r + BROAD_MARGIN in a
    substep, in index order), `hit` (near pair touched), `log` (keys i n + j of touched pairs),
    `ref` (n, 2), `wbits` (n,), `drive` (n, 5: holonomic target velocity, the velocity change
    its drive applied in the last substep, the warm start of the next (zero it for new robots),
    and whether the robot touches a robot or wall in this substep), `trig` (n, 2) scratch.
    Returns (0, 0) when done, or (which, size) where a work array is too small to go on:
    `which` `_SHORT_NEAR` (near), `_SHORT_CAND` (cand and hit) or `_SHORT_LOG` (log) needs
    `size` rows; the robots are then partly stepped (the caller steps a copy and starts again
    with the array grown: the work arrays are never reassigned here, as a reassigned array
    costs atomic reference counts in every substep).
    """
    n = pos.shape[0]
    width, height, dt, dv_max, dw_max, vmax = phys[0], phys[1], phys[2], phys[3], phys[4], phys[5]
    holonomic = phys[6] != 0.0
    diam = 2.0 * radius
    diam2 = diam * diam
    broad2 = (diam + BROAD_MARGIN) ** 2
    touch2 = (diam + CONTACT_TOLERANCE) ** 2
    xhi, yhi = width - radius, height - radius
    half = 0.5 * dt
    inv_dt = 1.0 / dt
    skin2 = (diam + VERLET_SKIN) ** 2
    stale2 = (0.5 * (VERLET_SKIN - BROAD_MARGIN)) ** 2
    nn = 0
    n_log = 0
    relisted = False  # a rebuild after a touch: the log may hold a pair twice
    for i in range(n):  # a fresh Verlet list at every control step keeps arenas independent
        ref[i, 0], ref[i, 1] = math.inf, math.inf
        wbits[i] = 0
    for _sub in range(substeps):
        for i in range(n):
            pos[i, 0] = pos[i, 0] + vel[i, 0] * dt
            pos[i, 1] = pos[i, 1] + vel[i, 1] * dt
            ang[i] = ang[i] + angvel[i] * dt
        moved2 = 0.0
        for i in range(n):
            dx, dy = pos[i, 0] - ref[i, 0], pos[i, 1] - ref[i, 1]
            moved2 = max(moved2, dx * dx + dy * dy)
        if moved2 > stale2:
            nn = 0
            relisted = relisted or n_log > 0
            for i in range(n):
                ref[i, 0], ref[i, 1] = pos[i, 0], pos[i, 1]
            nn = _relist(pos, near, skin2)
            if nn < 0:
                return _SHORT_NEAR, 2 * near.shape[0]
            if hit.shape[0] < nn:
                return _SHORT_CAND, nn
            for q in range(nn):
                hit[q] = 0
        if log.shape[0] < n_log + nn:  # each listed pair is logged at most once per list
            return _SHORT_LOG, n_log + nn
        nc = 0
        if holonomic:
            for i in range(n):
                drive[i, 4] = 0.0
        for q in range(nn):
            i, j = near[q, 0], near[q, 1]
            dx, dy = pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1]
            d2 = dx * dx + dy * dy
            if d2 < broad2:
                cand[nc, 0], cand[nc, 1] = i, j
                nc += 1
                if holonomic and d2 < touch2:
                    drive[i, 4] = drive[j, 4] = 1.0
                if d2 < touch2 and hit[q] == 0:
                    hit[q] = 1
                    log[n_log] = i * n + j
                    n_log += 1
        walled = False
        for i in range(n):
            xi, yi = pos[i, 0], pos[i, 1]
            if (yi - radius < CONTACT_TOLERANCE or xhi - xi < CONTACT_TOLERANCE
                    or yhi - yi < CONTACT_TOLERANCE or xi - radius < CONTACT_TOLERANCE):
                walled = True
                if holonomic:
                    drive[i, 4] = 1.0
            if yi - radius < CONTACT_TOLERANCE:
                wbits[i] |= np.uint8(1)
            if xhi - xi < CONTACT_TOLERANCE:
                wbits[i] |= np.uint8(2)
            if yhi - yi < CONTACT_TOLERANCE:
                wbits[i] |= np.uint8(4)
            if xi - radius < CONTACT_TOLERANCE:
                wbits[i] |= np.uint8(8)
        # overlap projection: pairs in index order, then the walls
        for _it in range(POSITION_ITERATIONS if nc else 1):
            for c in range(nc):
                i, j = cand[c, 0], cand[c, 1]
                dx, dy = pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1]
                d2 = dx * dx + dy * dy
                if d2 < diam2:
                    d = math.sqrt(d2)
                    if d > 1e-12:
                        nx, ny = dx / d, dy / d
                    else:  # coincident centres: a fixed direction keeps it deterministic
                        nx, ny = 1.0, 0.0
                    corr = 0.5 * (diam - d)
                    pos[i, 0] -= nx * corr
                    pos[i, 1] -= ny * corr
                    pos[j, 0] += nx * corr
                    pos[j, 1] += ny * corr
            for i in range(n):
                pos[i, 0] = min(max(pos[i, 0], radius), xhi)
                pos[i, 1] = min(max(pos[i, 1], radius), yhi)
        # drive: velocity towards the command, limited like the pymunk world's joints
        if holonomic:
            for i in range(n):
                drive[i, 0], drive[i, 1] = holonomic_target(vel[i, 0], vel[i, 1], cmd[i, 0],
                                                            cmd[i, 1], vmax)
                # warm start with the last substep's change, as pymunk's cached joint impulse
                vel[i, 0] += drive[i, 2]
                vel[i, 1] += drive[i, 3]
            _holonomic_pass(vel, drive, dv_max, True)
        else:
            # the cosines and sines first: a libm call per robot between the square roots
            # of the next loop would hold each robot's chain up until the call returns
            for i in range(n):
                phi = ang[i] + cmd[i, 1] * half
                trig[i, 0], trig[i, 1] = math.cos(phi), math.sin(phi)
            for i in range(n):
                dvx = cmd[i, 0] * trig[i, 0] - vel[i, 0]
                dvy = cmd[i, 0] * trig[i, 1] - vel[i, 1]
                norm = math.sqrt(dvx * dvx + dvy * dvy)
                if norm > dv_max:
                    f = dv_max / norm
                    dvx, dvy = dvx * f, dvy * f
                vel[i, 0] += dvx
                vel[i, 1] += dvy
                dw = min(max(cmd[i, 1] - angvel[i], -dw_max), dw_max)
                angvel[i] += dw
        # velocity contacts: no approach beyond the gap within the next substep; a holonomic
        # drive is one more velocity constraint in these passes (pymunk solves its pivot joint
        # with the contacts), so a pushed robot's drive holds its velocity against the push
        passes = VELOCITY_ITERATIONS if nc or (holonomic and walled) else 1
        for it in range(passes):
            for c in range(nc):
                i, j = cand[c, 0], cand[c, 1]
                dx, dy = pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1]
                d = math.sqrt(dx * dx + dy * dy)
                if d > 1e-12:
                    nx, ny = dx / d, dy / d
                else:
                    nx, ny = 1.0, 0.0
                floor = -max(d - diam, 0.0) * inv_dt
                vn = (vel[j, 0] - vel[i, 0]) * nx + (vel[j, 1] - vel[i, 1]) * ny
                if vn < floor:
                    imp = 0.5 * (floor - vn)
                    # Coulomb friction: the sliding speed drops by at most mu times the push
                    vt = (vel[j, 1] - vel[i, 1]) * nx - (vel[j, 0] - vel[i, 0]) * ny
                    ft = min(0.5 * abs(vt), ROBOT_ROBOT_FRICTION * imp)
                    ft = ft if vt > 0.0 else -ft
                    vel[i, 0] += -nx * imp - ny * ft
                    vel[i, 1] += -ny * imp + nx * ft
                    vel[j, 0] += nx * imp + ny * ft
                    vel[j, 1] += ny * imp - nx * ft
            for i in range(n):
                x, y = pos[i, 0], pos[i, 1]
                vx, vy = vel[i, 0], vel[i, 1]
                x_lo, x_hi = (radius - x) * inv_dt, (xhi - x) * inv_dt
                y_lo, y_hi = (radius - y) * inv_dt, (yhi - y) * inv_dt
                # friction along a wall: at most mu times the normal velocity it removes
                push_x = vx - min(max(vx, x_lo), x_hi)
                push_y = vy - min(max(vy, y_lo), y_hi)
                if push_y != 0.0:
                    vx = _towards_zero(vx, ROBOT_WALL_FRICTION * abs(push_y))
                if push_x != 0.0:
                    vy = _towards_zero(vy, ROBOT_WALL_FRICTION * abs(push_x))
                vel[i, 0] = min(max(vx, x_lo), x_hi)
                vel[i, 1] = min(max(vy, y_lo), y_hi)
            if holonomic and passes > 1:
                _holonomic_pass(vel, drive, dv_max, False)
    _count(n, log, n_log, relisted, wbits, robot_contacts, wall_contacts)
    return 0, 0


@numba.njit(cache=True)
def arena_steps(substeps, radius, phys, rec, drive, rows, starts, cmd, near, cand, hit, log, ref,
                wbits, robot_contacts, wall_contacts, first):  # pragma: no cover
    """`control_step` of every arena in one call, over records kept per slot.

    rec (m, 6) (angle [rad], x, y [m], vx, vy [m/s], w [rad/s]) and drive (m, 5) (see
    `control_step`) of m slots; arena b's robots are the slots rows[starts[b]:starts[b + 1]]
    (ascending), stepped with commands cmd[starts[b]:starts[b + 1]] (units of `control_step`).
    Each arena's robots are gathered into compact rows, stepped by `control_step` (the work
    arrays near .. wbits shared: each control step starts them afresh) and written back, so an
    arena gives bitwise what `control_step` gives it alone. robot_contacts, wall_contacts (m,)
    get the counts of the stepped slots. Arenas `first` on are stepped; where a work array is
    too small for arena b the call stops there (b's records untouched) and returns (b, which,
    size) of `control_step` for the caller to grow it and call again from b (`Buffers`), else
    (B, 0, 0). Only ints come back: returning the work arrays cost boxing each of them."""
    n_arenas = starts.shape[0] - 1
    k_max = 0
    for b in range(n_arenas):
        k_max = max(k_max, starts[b + 1] - starts[b])
    pos = np.empty((k_max, 2))
    ang = np.empty(k_max)
    vel = np.empty((k_max, 2))
    angvel = np.empty(k_max)
    loc_drive = np.empty((k_max, 5))
    trig = np.empty((k_max, 2))
    rc = np.empty(k_max, dtype=np.int64)
    wc = np.empty(k_max, dtype=np.int64)
    for b in range(first, n_arenas):
        lo = starts[b]
        k = starts[b + 1] - lo
        if k == 0:
            continue
        for q in range(k):
            s = rows[lo + q]
            ang[q], pos[q, 0], pos[q, 1] = rec[s, 0], rec[s, 1], rec[s, 2]
            vel[q, 0], vel[q, 1], angvel[q] = rec[s, 3], rec[s, 4], rec[s, 5]
            for f in range(5):
                loc_drive[q, f] = drive[s, f]
        which, size = control_step(
            substeps, radius, phys, pos[:k], ang[:k], vel[:k], angvel[:k], cmd[lo:lo + k],
            near, cand, hit, log, ref, wbits, loc_drive[:k], trig, rc[:k], wc[:k])
        if which != 0:  # rec and drive untouched: the caller grows the array, steps b again
            return b, which, size
        for q in range(k):
            s = rows[lo + q]
            rec[s, 0], rec[s, 1], rec[s, 2] = ang[q], pos[q, 0], pos[q, 1]
            rec[s, 3], rec[s, 4], rec[s, 5] = vel[q, 0], vel[q, 1], angvel[q]
            for f in range(5):
                drive[s, f] = loc_drive[q, f]
            robot_contacts[s], wall_contacts[s] = rc[q], wc[q]
    return n_arenas, 0, 0


@numba.njit(cache=True)
def _relist(pos, near, skin2):  # pragma: no cover
    """Fill `near` with the pairs (i < j, in index order) closer than sqrt(skin2) [m] by an
    all-pairs scan; returns their number, or -1 if `near` is too small."""
    n = pos.shape[0]
    nn = 0
    cap = near.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            dx, dy = pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1]
            if dx * dx + dy * dy < skin2:
                if nn == cap:
                    return -1
                near[nn, 0], near[nn, 1] = i, j
                nn += 1
    return nn


@numba.njit(cache=True)
def _holonomic_pass(vel, drive, dv_max, every):  # pragma: no cover
    """Move the velocity of every robot (`every`) or of each robot in touch (`drive[:, 4]`)
    towards its holonomic drive
    target `drive[:, :2]`, the substep's total change `drive[:, 2:4]` kept within `dv_max`
    (norm): an accumulated, clamped impulse, as pymunk's pivot joint solved with its contacts
    (which exist only once shapes touch: a robot merely approaching keeps its drive's change)."""
    for i in range(vel.shape[0]):
        if not every and drive[i, 4] == 0.0:
            continue
        ax = drive[i, 2] + (drive[i, 0] - vel[i, 0])
        ay = drive[i, 3] + (drive[i, 1] - vel[i, 1])
        norm = math.sqrt(ax * ax + ay * ay)
        if norm > dv_max:
            f = dv_max / norm
            ax, ay = ax * f, ay * f
        vel[i, 0] += ax - drive[i, 2]
        vel[i, 1] += ay - drive[i, 3]
        drive[i, 2], drive[i, 3] = ax, ay


@numba.njit(cache=True)
def _count(n, log, n_log, relisted, wbits, robot_contacts, wall_contacts):  # pragma: no cover
    """Distinct robots touched per robot from the pair keys `log[:n_log]` (sorted and made
    unique first if a rebuilt Verlet list may have logged a pair twice), distinct walls from
    the wall bits."""
    for i in range(n):
        robot_contacts[i] = 0
        w = wbits[i]
        c = 0
        while w:
            c += 1
            w &= w - np.uint8(1)
        wall_contacts[i] = c
    keys = np.sort(log[:n_log]) if relisted else log[:n_log]
    last = -1
    for k in range(n_log):
        key = keys[k]
        if relisted and key == last:
            continue
        last = key
        robot_contacts[key // n] += 1
        robot_contacts[key % n] += 1
