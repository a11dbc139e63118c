"""Rigid-body world of disc robots in a walled arena: the only module that imports pymunk.

Description
-----------
Robots are dynamic discs (no gravity, no damping) inside four static walls whose inner faces lie
exactly on the boundary of [0, W] x [0, H]. Each robot is driven through a kinematic *control
body* joined to it by a `PivotJoint` and, for unicycle actuation, a `GearJoint` (pymunk's tank
example). Both joints have `max_bias = 0` (they correct velocity only, never position) and a
finite `max_force`, so a robot follows its command in free motion but pushes others, and is
pushed, with a bounded force; contacts stay rigid. Writing a dynamic body's velocity directly
would discard contact impulses and let robots tunnel through walls and each other.

Every physics substep the control bodies' velocities are set from the robots' current state
(read and written for all bodies at once with `pymunk.batch`'s C iterators, the velocities
computed by a numba kernel; no per-body Python loops). The whole substep loop (read bodies,
set control velocities, write them, `cpSpaceStep`, read the contact arbiters) is one compiled
call that drives pymunk's C functions through ctypes handles: the C calls and their order are
those of `pymunk.batch` and `Space.step`, so results are bitwise the same (tests/test_physics.py
checks against the public API), minus ~6 us of Python per substep. That compiled path relies on
pymunk's private C layer (`pymunk._chipmunk`: struct offsets, sizes, pointer width, function
names); `compiled_path_status()` checks all of them at first use and runs a short jammed world on
both paths, which must agree bitwise. If anything differs (another pymunk release than the
probed `PROBED_PYMUNK`, another platform) the World warns once and drives pymunk through
`pymunk.batch`'s public functions and `Space.step` instead (`World(pymunk_path=...)` chooses;
same results, about 3x the physics time at n = 10). The control velocities:

* unicycle (v [m/s], omega [rad/s]): control velocity v * (cos phi, sin phi) and angular
  velocity omega. pymunk integrates positions at the start of a step with the velocity solved
  in the previous one, so phi is the heading at the middle of the *next* integration interval,
  phi = theta + w * dt + omega * dt / 2 (theta, w: the robot's current angle and angular
  velocity). The position then integrates the unicycle to second order; the velocity differs
  from the instantaneous heading by at most omega_max * dt / 2, which is below 1% of the speed
  for dt <= 4 ms (default: 16 substeps of a 50 ms control step, 0.76%).
* holonomic (ax, ay) [m/s^2], the paper's point mass x'' = u: the control velocity is the
  robot's current velocity plus u * dt, its norm clamped at `holonomic_max_speed`. The robot has
  an infinite moment of inertia, so its heading never changes.

Settings (SI units; pymunk's pixel-scale defaults are replaced)
---------------------------------------------------------------
| setting | value | why |
|---|---|---|
| `collision_slop` | 0.5 mm | allowed overlap before correction; well inside the 2 mm / 5 mm limits |
| `collision_bias` | 0 | overlap beyond the slop is removed in one substep (split-impulse bias: it moves positions without adding velocity) |
| `iterations` | 10 | fixed solver iterations (deterministic cost and result) |
| `damping`, `gravity` | 1, (0, 0) | a top-down arena |
| pivot `max_force` | mass * 60 m/s^2 | free motion tracks a change of v by v_max within 2.1 ms; stronger drives pile more momentum into jams (more overlap) |
| pivot `max_force`, holonomic | mass * 2 * max_accel | applies any command; a pushed point mass yields to contacts (x'' = u + contact forces) |
| gear `max_force` | moment * 4000 rad/s^2 | likewise for a full turn-rate reversal (2 omega_max) |
| friction | 0.1 robot-robot and robot-wall | small: robots slide past each other and along walls |
| elasticity | 0 | no bouncing |

Measured (tests/test_physics.py; robots jammed at their limits into the centre, corners and
walls): 50 robots for 10^4 steps, robot-robot overlap < 1 mm and wall penetration < 1 mm
(unicycle), < 2 mm and < 1 mm (holonomic); 100 robots for 2 x 10^4 steps, < 1.4 / 1.1 mm
(unicycle), < 2.4 / 1.5 mm (holonomic). Overlap is found only once shapes overlap, so a fresh
impact penetrates up to speed * dt: 0.4 mm (unicycle) and 1.6 mm (holonomic, 0.5 m/s) into a
wall, twice that between two robots. Free robots' lateral slip is at most 0.76% of their
speed. Robots squeezed between others can briefly be pushed faster than their own speed limit
(rigid discs pinched at an angle), up to about 2.5 x max_speed (unicycle) and 1.8 x
holonomic_max_speed.

Contacts: after every substep the active arbiters are read with `pymunk.batch`; a touching pair
counts once per robot per control step (`robot_contacts`: distinct robots touched,
`wall_contacts`: distinct walls touched). Bodies and constraints are inserted in ascending slot
order, so the same inputs give bitwise-identical results.
"""

from __future__ import annotations

import ctypes
import functools
import math
import warnings
import weakref
from dataclasses import dataclass

import numba
import numpy as np
import pymunk
from numpy.typing import ArrayLike, NDArray
from pymunk import batch

try:  # numba's extension API, for `_c_call` (the compiled path only)
    from llvmlite import ir
    from numba.core import cgutils, types
    from numba.extending import intrinsic
    _EXTENSION_ERROR = None
except ImportError as _err:  # pragma: no cover - depends on numba's layout
    _EXTENSION_ERROR = f"numba's extension API is not importable ({_err})"

    def intrinsic(fn):
        return fn

try:  # pymunk's private C layer, used by the compiled path only (see `compiled_path_status`)
    from pymunk._chipmunk import ffi as _ffi
    from pymunk._chipmunk import lib as _lib
except ImportError:  # pragma: no cover - depends on the pymunk build
    _ffi = _lib = None

from curve_env.robot import RobotParams, drive_commands, wheel_limit

ACTUATIONS = ("unicycle", "holonomic")
PYMUNK_PATHS = ("auto", "compiled", "public")
"""how `World` drives pymunk: "compiled" (one numba call per control step through pymunk's
private C layer, checked at first use by `compiled_path_status`), "public" (pymunk.batch's public
functions, a Python loop per substep, bitwise the same results), "auto" (compiled if the probe
passed, else public with one warning)"""
PROBED_PYMUNK = "7.4.0"
"""the pymunk release whose private layout the compiled path was written against (pinned in
pyproject.toml); other releases are used only if the probe passes"""

COLLISION_SLOP = 0.0005
"""overlap allowed before the solver pushes shapes apart [m]"""
COLLISION_BIAS = 0.0
"""fraction of overlap left after one second; 0 removes it within a substep"""
SOLVER_ITERATIONS = 10
"""fixed number of solver iterations per substep"""
DRIVE_ACCEL = 60.0
"""pivot max_force / robot mass [m/s^2]: the linear traction of a robot's drive"""
HOLONOMIC_DRIVE_MARGIN = 2.0
"""holonomic pivot max_force / (mass * max_accel): enough to apply any command, soft in jams"""
TURN_ACCEL = 4000.0
"""gear max_force / robot moment [rad/s^2]: the angular traction of a robot's drive"""
ROBOT_ROBOT_FRICTION = 0.1
"""Coulomb friction coefficient between two robots"""
ROBOT_WALL_FRICTION = 0.1
"""Coulomb friction coefficient between a robot and a wall"""
WALL_HALF_THICKNESS = 0.05
"""radius of the wall segments, which lie outside the arena [m]"""

# pymunk multiplies the two shapes' friction; these give the coefficients above.
_ROBOT_SHAPE_FRICTION = math.sqrt(ROBOT_ROBOT_FRICTION)
_WALL_SHAPE_FRICTION = ROBOT_WALL_FRICTION / _ROBOT_SHAPE_FRICTION

_READ_FIELDS = (
    batch.BodyFields.ANGLE | batch.BodyFields.VELOCITY | batch.BodyFields.ANGULAR_VELOCITY
)
_STATE_FIELDS = _READ_FIELDS | batch.BodyFields.POSITION
_WRITE_FIELDS = batch.BodyFields.VELOCITY | batch.BodyFields.ANGULAR_VELOCITY
_ARBITER_FIELDS = batch.ArbiterFields.BODY_A_ID | batch.ArbiterFields.BODY_B_ID


def _columns(fields: batch.BodyFields) -> tuple[int, dict[batch.BodyFields, slice]]:
    layout = batch.get_body_layout(fields)
    cols = {f: slice(layout[f][0], layout[f][0] + layout[f][1]) for f in batch.BodyFields
            if f in fields and f != batch.BodyFields.BODY_ID}
    return layout.float_stride, cols


_READ_STRIDE, _READ_COLS = _columns(_READ_FIELDS)
_STATE_STRIDE, _STATE_COLS = _columns(_STATE_FIELDS)
_WRITE_STRIDE, _WRITE_COLS = _columns(_WRITE_FIELDS)
# the kernels index records as (angle, vx, vy, w) and (angle, x, y, vx, vy, w), write (vx, vy, w)
if (_READ_STRIDE, _STATE_STRIDE, _WRITE_STRIDE) != (4, 6, 3) or [
    _STATE_COLS[batch.BodyFields.ANGLE], _STATE_COLS[batch.BodyFields.POSITION],
    _STATE_COLS[batch.BodyFields.VELOCITY], _STATE_COLS[batch.BodyFields.ANGULAR_VELOCITY],
] != [slice(0, 1), slice(1, 3), slice(3, 5), slice(5, 6)] or [
    _READ_COLS[batch.BodyFields.ANGLE], _READ_COLS[batch.BodyFields.VELOCITY],
    _READ_COLS[batch.BodyFields.ANGULAR_VELOCITY], _WRITE_COLS[batch.BodyFields.VELOCITY],
] != [slice(0, 1), slice(1, 3), slice(3, 4), slice(0, 2)]:
    raise ImportError(f"unexpected pymunk.batch record layout {_READ_COLS}, {_WRITE_COLS}")


def _address(cdata) -> int:
    return int(_ffi.cast("uintptr_t", cdata))


@dataclass(frozen=True)
class _Handles:
    """pymunk's C functions that the compiled path calls (made once, after the probe)."""

    get_bodies: object
    set_bodies: object
    get_arbiters: object
    functions: NDArray[np.uint64]
    """addresses of cpSpaceStep, cpSpaceEachBody, cpSpaceEachCachedArbiter and the C library's
    memmove, as `_run_substeps` takes them (`_c_call` calls an address)"""
    callbacks: NDArray[np.uint64]


@functools.cache
def _handles() -> _Handles:
    get_b = _ffi.addressof(_lib, "pmSpaceBodyGetIteratorFuncBatched")
    set_b = _ffi.addressof(_lib, "pmSpaceBodySetIteratorFuncBatched")
    get_a = _ffi.addressof(_lib, "pmSpaceArbiterIteratorFuncBatched")
    functions = [_address(_ffi.addressof(_lib, name))
                 for name in ("cpSpaceStep", "cpSpaceEachBody", "cpSpaceEachCachedArbiter")]
    return _Handles(
        get_bodies=get_b, set_bodies=set_b, get_arbiters=get_a,
        functions=np.array([*functions, _C_MEMMOVE], dtype=np.uint64),
        callbacks=np.array([_address(get_b), _address(set_b), _address(get_a)], dtype=np.uint64),
    )


@intrinsic
def _c_call(typingctx, address, args):  # pragma: no cover (compiled)
    """Call the C function at `address` (an integer) with the values of the tuple `args`
    (pointers as uint64 addresses, doubles as float64), ignoring what it returns.

    The callee's C prototype is read off the argument types: uint64 is a pointer or size_t
    (the same calling convention as `void *` on 64-bit targets), float64 a double. Taking an
    address, not a ctypes function object, keeps kernels cacheable and spares each call of
    the kernel numba's typing of ctypes objects (about 3 us per such argument)."""
    if not isinstance(address, types.Integer) or not isinstance(args, types.BaseTuple):
        return None

    def codegen(context, builder, signature, llargs):
        values = cgutils.unpack_tuple(builder, llargs[1], len(args))
        proto = ir.FunctionType(ir.VoidType(), [context.get_value_type(t) for t in args])
        builder.call(builder.inttoptr(llargs[0], proto.as_pointer()), values)
        return context.get_dummy_value()

    return types.none(address, args), codegen


_ARRAY_LAYOUT = {"num": 0, "max": 4, "arr": 8}
"""byte offsets in pymunk's pmFloatArray / pmIntArray structs (int num, int max, pointer arr)
that `_header` and the compiled loop read and write"""
_BATCHED_LAYOUT = {"intArray": 0, "floatArray": 8, "fields": 16}
"""byte offsets in pymunk's pmBatchedData struct"""
_C_NAMES = ("cpSpaceStep", "cpSpaceEachBody", "cpSpaceEachCachedArbiter",
            "pmSpaceBodyGetIteratorFuncBatched", "pmSpaceBodySetIteratorFuncBatched",
            "pmSpaceArbiterIteratorFuncBatched", "pmFloatArrayFree", "pmIntArrayFree")


_PROBE = "_probe"
"""pymunk_path of the probe's own compiled world (skips the probe it is part of)"""


@functools.cache
def compiled_path_status() -> tuple[bool, str]:
    """(usable, why) for the compiled path, checked once per process: the struct offsets, sizes
    and pointer width it relies on, the private names it uses, then a short run of jammed robots
    (contacts, walls) on both paths that must agree bitwise."""
    problem = _layout_problem()
    if problem is None:
        try:
            problem = _compare_paths()
        except Exception as err:  # noqa: BLE001  (a changed private layer can fail in any way)
            problem = f"the probe run failed: {type(err).__name__}: {err}"
    if problem is not None:
        return False, problem
    return True, f"layout and a bitwise run agree with pymunk.batch (pymunk {pymunk.version})"


def _use_compiled(pymunk_path: str) -> bool:
    if pymunk_path in ("public", _PROBE):
        return pymunk_path == _PROBE
    ok, why = compiled_path_status()
    if pymunk_path == "compiled" and not ok:
        raise ValueError(f"pymunk_path='compiled' is unavailable: {why}")
    if not ok:
        _warn_once(why)
    return ok


@functools.cache
def _warn_once(why: str) -> None:
    warnings.warn(f"curve_env.physics: pymunk's compiled path is off ({why}); using the public "
                  "pymunk.batch path (same results, slower)", RuntimeWarning, stacklevel=3)


def _compare_paths(steps: int = 30) -> str | None:
    """None if a compiled and a public world give bitwise the same run, else what differed."""
    robot = RobotParams()
    worlds = [World(robot, n_slots=6, pymunk_path=p) for p in (_PROBE, "public")]
    r = robot.radius
    pos = np.array([[r + 0.002, 0.3], [3 * r + 0.004, 0.3], [5 * r + 0.006, 0.3],
                    [0.5, 0.5], [0.5 + 2 * r + 0.001, 0.5], [1.0, 1.5 - r - 0.001]])
    head = np.array([np.pi, np.pi, np.pi, 0.0, np.pi, np.pi / 2])
    cmd = np.zeros((6, 2))
    cmd[:, 0] = robot.max_speed  # 0-2 push in a line into the left wall, 3 and 4 head-on
    cmd[5] = robot.max_speed, 0.3 * robot.max_omega  # 5 turns along the top wall
    touched = np.zeros(2, dtype=np.int64)
    try:
        for w in worlds:
            w.add(np.arange(6), pos, head)
        for _ in range(steps):
            for w in worlds:
                w.step(cmd)
            touched += worlds[0].state().robot_contacts.sum(), worlds[0].state().wall_contacts.sum()
        a, b = (w.state() for w in worlds)
    finally:
        for w in worlds:
            w.close()
    for name in ("position", "heading", "velocity", "angular_velocity", "robot_contacts",
                 "wall_contacts"):
        if getattr(a, name).tobytes() != getattr(b, name).tobytes():
            return f"the compiled and public paths differ in {name}"
    if not touched.all():
        return "the probe run made no robot and wall contacts (it would check nothing)"
    return None


def _layout_problem() -> str | None:
    """Why the private layout differs from what the compiled path assumes, or None."""
    if _ffi is None:
        return "pymunk._chipmunk is not importable"
    if _EXTENSION_ERROR is not None:
        return _EXTENSION_ERROR
    if ctypes.sizeof(ctypes.c_void_p) != 8 or _ffi.sizeof("void *") != 8:
        return "pointers are not 64-bit"
    if _ffi.sizeof("uintptr_t") != 8 or _ffi.sizeof("cpFloat") != 8:
        return "uintptr_t or cpFloat is not 8 bytes"
    for struct, offsets, size in (("pmFloatArray", _ARRAY_LAYOUT, 16),
                                  ("pmIntArray", _ARRAY_LAYOUT, 16),
                                  ("pmBatchedData", _BATCHED_LAYOUT, 24)):
        got = {f: _ffi.offsetof(struct, f) for f, _ in _ffi.typeof(struct).fields}
        if got != offsets or _ffi.sizeof(struct) != size:
            return f"{struct} layout {got} ({_ffi.sizeof(struct)} bytes), expected {offsets}"
    missing = [n for n in _C_NAMES if not hasattr(_lib, n)]
    if missing:
        return f"pymunk's C library lacks {missing}"
    probe = batch.Buffer()
    if not (hasattr(probe, "_float_arr") and hasattr(probe, "_int_arr")):
        return "pymunk.batch.Buffer has no _float_arr / _int_arr"
    space = pymunk.Space()
    if not all(hasattr(space, a) for a in ("_space", "_bodies_to_check", "_removed_shapes")):
        return "pymunk.Space lacks _space / _bodies_to_check / _removed_shapes"
    return None


def _numpy_buffer(values: NDArray[np.float64]) -> batch.Buffer:
    """A `pymunk.batch.Buffer` reading or writing `values` (flat float64) in place.

    pymunk 7.4's `Buffer()` allocates two C arrays and never frees them (about 0.7 KB each time,
    so a leak on every reset and every add/remove here). They are freed at once and replaced by
    structs that cffi owns and frees with the Buffer.
    """
    buf = batch.Buffer()
    _lib.pmFloatArrayFree(buf._float_arr)
    _lib.pmIntArrayFree(buf._int_arr)
    buf._float_arr = _ffi.new("pmFloatArray *")
    buf._int_arr = _ffi.new("pmIntArray *")
    buf.set_float_buf(values)
    return buf


def _header(array, dtype) -> NDArray:
    """A numpy view of a batch array's C header (int num, int max, pointer arr): int32 (num,
    max, ...) or uint64 (num | max << 32, arr); the cffi struct owning it outlives the view's use."""
    return np.frombuffer(_ffi.buffer(array, _ffi.sizeof(array[0])), dtype=dtype)


def _free_pymunk_arrays(buffers: tuple[batch.Buffer, ...]) -> None:
    """Free the C arrays of Buffers whose data pymunk owns and grows (see `_numpy_buffer`)."""
    for buf in buffers:
        _lib.pmFloatArrayFree(buf._float_arr)
        _lib.pmIntArrayFree(buf._int_arr)
        buf._float_arr = buf._int_arr = _ffi.NULL


class _BatchCall:
    """One `pymunk.batch` call (get/set bodies, get arbiters) with its argument struct made once.

    `pymunk.batch.get_space_bodies` and its siblings build a cffi struct on every call, about
    10 us each: more than the whole pymunk step of 10 robots, three times per substep. This makes
    the same C call through pymunk's own batch iterator functions on a struct built once.
    """

    def __init__(self, space: pymunk.Space, each, func, fields, buffer: batch.Buffer) -> None:
        self._each = each
        self._space = space._space
        self._func = func
        self.buffer = buffer  # keeps the arrays the struct points to alive
        self._data = _ffi.new("pmBatchedData *")
        self._data.fields = fields.value
        self._data.floatArray = buffer._float_arr
        self._data.intArray = buffer._int_arr
        self.floats = buffer._float_arr
        self.ints = buffer._int_arr

    def __call__(self) -> None:
        self._each(self._space, self._func, self._data)

    @property
    def args(self) -> tuple:
        """(C function, arguments) to call it without a Python method call in a hot loop."""
        return self._each, (self._space, self._func, self._data)


@numba.njit(cache=True)
def _unicycle_substep(rec, write, robot_rows, control_rows, v, omega, dt):  # pragma: no cover
    """Fill `write` (rows, 3: vx, vy, w) from `rec` (rows, 4: angle, vx, vy, w): every body keeps
    its velocity, control bodies get v (cos phi, sin phi) and omega (see the module docstring)."""
    for i in range(write.shape[0]):
        write[i, 0] = rec[i, 1]
        write[i, 1] = rec[i, 2]
        write[i, 2] = rec[i, 3]
    half = 0.5 * dt
    for j in range(robot_rows.shape[0]):
        r, c = robot_rows[j], control_rows[j]
        phi = rec[r, 0] + rec[r, 3] * dt + omega[j] * half
        write[c, 0] = v[j] * math.cos(phi)
        write[c, 1] = v[j] * math.sin(phi)
        write[c, 2] = omega[j]


@numba.njit(cache=True)
def holonomic_target(vx, vy, dvx, dvy, vmax):  # pragma: no cover
    """A holonomic drive's target velocity [m/s]: the robot's velocity (vx, vy) plus the
    substep's change (dvx, dvy), its norm clamped at `vmax` [m/s] (both backends' kernels)."""
    x = vx + dvx
    y = vy + dvy
    speed = math.sqrt(x * x + y * y)
    if speed > vmax:
        f = vmax / max(speed, 1e-300)
        x, y = x * f, y * f
    return x, y


@numba.njit(cache=True)
def _holonomic_substep(rec, write, robot_rows, control_rows, dv, vmax):  # pragma: no cover
    """Fill `write` like `_unicycle_substep`; control bodies get the robot's velocity plus
    `dv` (robots, 2), its norm clamped at `vmax`, and no turn rate."""
    for i in range(write.shape[0]):
        write[i, 0] = rec[i, 1]
        write[i, 1] = rec[i, 2]
        write[i, 2] = rec[i, 3]
    for j in range(robot_rows.shape[0]):
        r, c = robot_rows[j], control_rows[j]
        x, y = holonomic_target(rec[r, 1], rec[r, 2], dv[j, 0], dv[j, 1], vmax)
        write[c, 0] = x
        write[c, 1] = y
        write[c, 2] = 0.0


_C_MEMMOVE = ctypes.cast(ctypes.memmove, ctypes.c_void_p).value
"""address of the C library's memmove, through ctypes' own handle on it (portable, no libc
lookup)"""


@numba.njit(cache=True)
def _run_substeps(functions, ptrs, callbacks,  # pragma: no cover
                  read_hdr, write_hdr, arb_hdr, read_rec, write, robot_rows, control_rows,
                  unicycle, v, omega, dv, vmax, dt, substeps, n_read, n_written, keys,
                  node_ids, node_vals, n_nodes):
    """The `substeps` substeps of a control step, all in one compiled call.

    Each substep: read every body (`pymunk.batch` get iterator into `read_rec`), set the control
    bodies' velocities (`_unicycle_substep` / `_holonomic_substep` into `write`), write them (set
    iterator), `cpSpaceStep(dt)`, then read the cached arbiters' body ids and append one key
    lo * n_nodes + hi per pair to `keys` (nodes: robot slots, then walls). The same C calls in the
    same order as the Python loop they replace, so results are bitwise identical.

    functions: addresses of (cpSpaceStep, cpSpaceEachBody, cpSpaceEachCachedArbiter, memmove);
    ptrs: (space, get data, set data, arbiter data) addresses; *_hdr: int32 (num, max) views of
    the batch arrays' headers (arb_hdr as uint64: num|max, data address). Returns (keys,
    n_keys), keys grown as needed, or n_keys = -1 if pymunk returned an unexpected body count.
    """
    space_step, each_body, each_arbiter, memmove = (functions[0], functions[1], functions[2],
                                                    functions[3])
    space, get_data, set_data, arb_data = ptrs[0], ptrs[1], ptrs[2], ptrs[3]
    n_keys = 0
    for _ in range(substeps):
        read_hdr[0] = 0
        _c_call(each_body, (space, callbacks[0], get_data))
        if read_hdr[0] != n_read:
            return keys, -1
        if unicycle:
            _unicycle_substep(read_rec, write, robot_rows, control_rows, v, omega, dt)
        else:
            _holonomic_substep(read_rec, write, robot_rows, control_rows, dv, vmax)
        write_hdr[0] = 0  # the set iterator reads records from the start
        _c_call(each_body, (space, callbacks[1], set_data))
        write_hdr[0] = n_written
        _c_call(space_step, (space, dt))
        arb_hdr[0] = arb_hdr[0] & np.uint64(0xFFFFFFFF00000000)  # num = 0, keep max
        _c_call(each_arbiter, (space, callbacks[2], arb_data))
        n_ids = np.int64(arb_hdr[0] & np.uint64(0xFFFFFFFF))
        if n_ids == 0:
            continue
        ids = np.empty(n_ids, dtype=np.uint64)
        _c_call(memmove, (np.uint64(ids.ctypes.data), arb_hdr[1], np.uint64(n_ids * 8)))
        keys, n_keys = _append_pair_keys(ids, keys, n_keys, node_ids, node_vals, n_nodes)
    return keys, n_keys


@numba.njit(cache=True)
def _append_pair_keys(ids, keys, n_keys, node_ids, node_vals, n_nodes):  # pragma: no cover
    """Append one key lo * n_nodes + hi per body-id pair of `ids` (2m,) (an arbiter's bodies)
    to `keys[:n_keys]`, growing it as needed; nodes from the sorted `node_ids` -> `node_vals`.
    Returns (keys, n_keys)."""
    need = n_keys + ids.shape[0] // 2
    if need > keys.shape[0]:
        grown = np.empty(max(need, 2 * keys.shape[0]), dtype=np.int64)
        grown[:n_keys] = keys[:n_keys]
        keys = grown
    last = node_ids.shape[0] - 1
    for k in range(ids.shape[0] // 2):
        a = node_vals[min(np.searchsorted(node_ids, ids[2 * k]), last)]
        b = node_vals[min(np.searchsorted(node_ids, ids[2 * k + 1]), last)]
        keys[n_keys] = min(a, b) * n_nodes + max(a, b)
        n_keys += 1
    return keys, n_keys


def alive_rows(rec: NDArray[np.float64], robot_rows: NDArray[np.int64]
               ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Rows of the live robots in slot order from records (angle, x, y, vx, vy, w): position
    (n, 2), heading wrapped to [-pi, pi) (n,), velocity (n, 2), angular velocity (n,).

    The arrays are made here and filled by the kernel: a numba kernel returning an array it
    made pays for boxing it (about 2 us each at 10 robots, more than filling it)."""
    n = robot_rows.shape[0]
    out = (np.empty((n, 2)), np.empty(n), np.empty((n, 2)), np.empty(n))
    _alive_rows_into(rec, robot_rows, *out)
    return out


@numba.njit(cache=True)
def _alive_rows_into(rec, robot_rows, position, heading, velocity,
                     angular_velocity):  # pragma: no cover
    """`alive_rows` into the arrays given."""
    n = robot_rows.shape[0]
    two_pi = 2.0 * math.pi
    for j in range(n):
        r = robot_rows[j]
        position[j, 0], position[j, 1] = rec[r, 1], rec[r, 2]
        wrapped = (rec[r, 0] + math.pi) % two_pi - math.pi
        heading[j] = wrapped - two_pi if wrapped >= math.pi else wrapped
        velocity[j, 0], velocity[j, 1] = rec[r, 3], rec[r, 4]
        angular_velocity[j] = rec[r, 5]


@dataclass
class _Bodies:
    """Per-robot arrays, one row per robot (see the subclasses for which rows). Fresh copies.

    Not frozen (nor its subclasses): a frozen dataclass sets every field through
    `object.__setattr__`, and the env makes a `LiveState` each step."""

    position: NDArray[np.float64]
    """(rows, 2) centre [m]"""
    heading: NDArray[np.float64]
    """(rows,) body angle, wrapped to [-pi, pi) [rad]"""
    velocity: NDArray[np.float64]
    """(rows, 2) world-frame velocity [m/s]"""
    angular_velocity: NDArray[np.float64]
    """(rows,) [rad/s]"""
    robot_contacts: NDArray[np.int64]
    """(rows,) distinct robots touched during the last control step"""
    wall_contacts: NDArray[np.int64]
    """(rows,) distinct walls touched during the last control step"""


@dataclass
class LiveState(_Bodies):
    """The live robots only: row j is the robot in slot `slots[j]`, slots ascending."""

    slots: NDArray[np.int64]
    """(n,) slot of each row"""


@dataclass
class WorldState(_Bodies):
    """Every slot: row s is slot s; dead slots hold zeros and `alive` False."""

    alive: NDArray[np.bool_]
    """(n_slots,) slot holds a robot"""


def check_world_args(robot: RobotParams, n_slots, arena, control_dt, substeps,
                     actuation) -> tuple[int, tuple[float, float], float, int]:
    """Validate a world's arguments (see `World`; every backend takes the same): returns
    (n_slots, (W, H) [m], control_dt [s], substeps); bad values raise ValueError naming them."""
    if not isinstance(robot, RobotParams):
        raise ValueError(f"robot must be a RobotParams, got {robot!r}")
    robot.validate()
    if isinstance(n_slots, bool) or not isinstance(n_slots, (int, np.integer)) or n_slots < 1:
        raise ValueError(f"n_slots must be an integer >= 1, got {n_slots!r}")
    try:
        width, height = (float(a) for a in arena)
    except (TypeError, ValueError):
        raise ValueError(f"arena must be (width, height) [m], got {arena!r}") from None
    if not all(math.isfinite(a) and a > 2.0 * robot.radius for a in (width, height)):
        raise ValueError(
            f"arena sides must be finite and > one robot diameter, got {arena!r}"
        )
    if not (isinstance(control_dt, (int, float)) and 0.0 < control_dt <= 1.0):
        raise ValueError(f"control_dt must be in (0, 1] s, got {control_dt!r}")
    if (isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer))
            or substeps < 1):
        raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
    if actuation not in ACTUATIONS:
        raise ValueError(f"actuation must be one of {ACTUATIONS}, got {actuation!r}")
    return int(n_slots), (width, height), float(control_dt), int(substeps)


def check_slots(slots: ArrayLike, occupied: NDArray[np.bool_], *, alive: bool
                ) -> NDArray[np.int64]:
    """`slots` as a 1-d int64 array of distinct slots in range, each occupied (`alive`) or
    empty (not `alive`) per `occupied` (n_slots,); else ValueError naming the slot."""
    n_slots = occupied.shape[0]
    arr = np.asarray(slots)
    if arr.ndim != 1 or not (arr.size == 0 or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"slots must be a 1-d integer array, got {slots!r}")
    arr = arr.astype(np.int64)
    bad = arr[(arr < 0) | (arr >= n_slots)]
    if bad.size:
        raise ValueError(f"slot {int(bad[0])} out of range [0, {n_slots})")
    if np.unique(arr).size != arr.size:
        raise ValueError(f"slots contain duplicates: {arr.tolist()}")
    for s in arr:
        if bool(occupied[s]) != alive:
            state = "empty" if alive else "occupied"
            raise ValueError(f"slot {int(s)} is {state}")
    return arr


def check_new_robots(slots: NDArray[np.int64], positions: ArrayLike, headings: ArrayLike,
                     radius: float, arena: tuple[float, float], live_positions: NDArray
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Validate robots to add in `slots` (k,) at `positions` (k, 2) [m], `headings` (k,) [rad]
    against the live robots at `live_positions` (n, 2) [m]: returns them as float arrays; raises
    ValueError for bad shapes, non-finite values, a robot not fully inside the arena (W, H) or
    one overlapping another robot."""
    k = slots.size
    pos = np.asarray(positions, dtype=np.float64)
    head = np.asarray(headings, dtype=np.float64)
    if pos.shape != (k, 2):
        raise ValueError(f"positions must have shape ({k}, 2), got {pos.shape}")
    if head.shape != (k,):
        raise ValueError(f"headings must have shape ({k},), got {head.shape}")
    faults = pose_faults(pos, head, radius, arena)
    if faults.any():
        i = int(np.flatnonzero(faults)[0])
        if faults[i] == 1:
            raise ValueError(f"slot {int(slots[i])}: non-finite pose {pos[i].tolist()}, {head[i]!r}")
        raise ValueError(f"slot {int(slots[i])}: robot at {pos[i].tolist()} not inside the arena")
    if k:  # each new robot against every live robot and every other new one
        others = np.concatenate([live_positions, pos])
        valid = np.ones((k, others.shape[0]), dtype=bool)
        valid[np.arange(k), others.shape[0] - k + np.arange(k)] = False  # not itself
        hit = np.flatnonzero(overlapping(pos, others[None, :, :], valid, radius))
        if hit.size:
            j = int(hit[-1])
            raise ValueError(
                f"slot {int(slots[j])}: robot at {pos[j].tolist()} overlaps another robot"
            )
    return pos, head


def pose_faults(positions: NDArray[np.float64], headings: NDArray[np.float64], radius: float,
                arena: tuple[float, float]) -> NDArray[np.int8]:
    """(k,) what is wrong with each pose to add, `positions` (k, 2) [m], `headings` (k,) [rad]:
    0 nothing, 1 not finite, 2 a robot of `radius` [m] not fully inside the arena (W, H) [m]."""
    finite = np.isfinite(positions).all(axis=1) & np.isfinite(headings)
    x, y = positions[:, 0], positions[:, 1]
    inside = (radius <= x) & (x <= arena[0] - radius) & (radius <= y) & (y <= arena[1] - radius)
    return np.where(finite, np.where(inside, 0, 2), 1).astype(np.int8)


def overlapping(positions: NDArray[np.float64], others: NDArray[np.float64],
                valid: NDArray[np.bool_], radius: float) -> NDArray[np.bool_]:
    """(k,) whether each robot at `positions` (k, 2) [m] overlaps (centres closer than 2
    `radius` [m]) one of the robots at `others` (k or 1, m, 2) [m] where `valid` (k, m)."""
    d = np.linalg.norm(positions[:, None, :] - others, axis=-1)
    return np.any((d < 2.0 * radius) & valid, axis=1)


def check_commands(commands: ArrayLike, n_slots: int, live_slots: NDArray[np.int64]
                   ) -> NDArray[np.float64]:
    """The rows (n, 2) of the occupied `live_slots` of `commands` (n_slots, 2); ValueError for a
    bad shape or dtype, or a non-finite row of a robot (naming its slot)."""
    cmd = np.asarray(commands)
    if cmd.shape != (n_slots, 2):
        raise ValueError(f"commands must have shape ({n_slots}, 2), got {cmd.shape}")
    if not (np.issubdtype(cmd.dtype, np.floating) or np.issubdtype(cmd.dtype, np.integer)):
        raise ValueError(f"commands must be real numbers, got dtype {cmd.dtype}")
    live = cmd[live_slots].astype(np.float64)
    bad = ~np.all(np.isfinite(live), axis=1)
    if bad.any():
        s = int(live_slots[np.argmax(bad)])
        raise ValueError(f"slot {s}: non-finite command {cmd[s].tolist()}")
    return live


@numba.njit(cache=True)
def _all_finite(a):  # pragma: no cover
    """Whether every value of the 2-d array `a` is finite (one pass, no temporaries: a quarter
    of the time of `np.isfinite(a).all()` for a few robots)."""
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            if not math.isfinite(a[i, j]):
                return False
    return True


def check_live_commands(live: ArrayLike, live_slots: NDArray[np.int64]) -> NDArray[np.float64]:
    """`live` (n, 2) commands of the occupied `live_slots` as float64; ValueError for a bad
    shape or a non-finite row (naming its slot)."""
    live = np.asarray(live, dtype=np.float64)
    if live.shape != (live_slots.size, 2):
        raise ValueError(f"live commands must have shape ({live_slots.size}, 2), "
                         f"got {live.shape}")
    if not _all_finite(live):
        row = int(np.flatnonzero(~np.isfinite(live).all(axis=1))[0])
        raise ValueError(f"slot {int(live_slots[row])}: non-finite command "
                         f"{live[row].tolist()}")
    return live


def check_motion(motion: ArrayLike, n: int) -> NDArray[np.float64]:
    """`motion` (n, 2) normalised motion actions of the n occupied slots as float64;
    ValueError for another shape (non-finite rows are named by the command check after
    `robot.drive_commands`)."""
    motion = np.asarray(motion, dtype=np.float64)
    if motion.shape != (n, 2):
        raise ValueError(f"motion must have shape ({n}, 2), got {motion.shape}")
    return motion


def holonomic_dv(accel: NDArray[np.float64], robot: RobotParams, dt: float) -> NDArray[np.float64]:
    """Velocity change per substep (n, 2) [m/s] of acceleration commands `accel` (n, 2)
    [m/s^2], their norm clipped at `robot.max_accel`, over dt [s]."""
    norm = np.linalg.norm(accel, axis=1, keepdims=True)
    accel = np.where(norm > robot.max_accel,
                     accel * (robot.max_accel / np.maximum(norm, 1e-300)), accel)
    return accel * dt


def world_state(live: LiveState, n_slots: int, robot_contacts: NDArray[np.int64],
                wall_contacts: NDArray[np.int64]) -> WorldState:
    """The `WorldState` over all `n_slots` slots of the live robots `live`, with copies of the
    per-slot contact counters (n_slots,)."""
    n, slots = n_slots, live.slots
    alive = np.zeros(n, dtype=bool)
    alive[slots] = True
    position, velocity = np.zeros((n, 2)), np.zeros((n, 2))
    heading, angular_velocity = np.zeros(n), np.zeros(n)
    position[slots], velocity[slots] = live.position, live.velocity
    heading[slots], angular_velocity[slots] = live.heading, live.angular_velocity
    return WorldState(alive=alive, position=position, heading=heading, velocity=velocity,
                      angular_velocity=angular_velocity, robot_contacts=robot_contacts.copy(),
                      wall_contacts=wall_contacts.copy())


@dataclass
class _Robot:
    body: pymunk.Body
    control: pymunk.Body
    shape: pymunk.Circle
    joints: tuple[pymunk.Constraint, ...]


class World:
    """Disc robots in a walled arena, stepped at the control rate with physics substeps.

    Arguments:
        robot: body and actuation limits of every robot.
        n_slots: number of robot slots; robots are added to and removed from slots.
        arena: (W, H) [m]; walls bound [0, W] x [0, H].
        control_dt: duration of one `step` [s].
        substeps: physics steps per `step`; dt = control_dt / substeps. Keep dt <= 4 ms for
            unicycle lateral slip below 1% at the maximum turn rate.
        actuation: "unicycle" (commands (v, omega)) or "holonomic" (commands (ax, ay)).
        pymunk_path: one of `PYMUNK_PATHS` (default "auto": the compiled path where
            `compiled_path_status()` allows it). Both give bitwise the same results.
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
        pymunk_path: str = "auto",
    ) -> None:
        n_slots, (width, height), control_dt, substeps = check_world_args(
            robot, n_slots, arena, control_dt, substeps, actuation)
        if pymunk_path not in PYMUNK_PATHS + (_PROBE,):
            raise ValueError(f"pymunk_path must be one of {PYMUNK_PATHS}, got {pymunk_path!r}")

        self.robot = robot
        self.n_slots = n_slots
        self.arena = (width, height)
        self.control_dt = control_dt
        self.substeps = substeps
        self.dt = self.control_dt / self.substeps
        self.actuation = actuation
        self.compiled = _use_compiled(pymunk_path)
        """True: the substep loop is one numba call through pymunk's C layer"""

        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.damping = 1.0
        space.iterations = SOLVER_ITERATIONS
        space.collision_slop = COLLISION_SLOP
        space.collision_bias = COLLISION_BIAS
        self._space: pymunk.Space | None = space
        self._walls = self._add_walls(space, width, height)
        self._robots: list[_Robot | None] = [None] * self.n_slots

        self._read = batch.Buffer()
        arbiters = batch.Buffer()
        if self.compiled:
            self._get_arbiters = _BatchCall(space, _lib.cpSpaceEachCachedArbiter,
                                            _handles().get_arbiters, _ARBITER_FIELDS, arbiters)
            self._free_arrays = weakref.finalize(self, _free_pymunk_arrays,
                                                 (self._read, arbiters))
        else:  # pymunk keeps these two Buffers' C arrays for the World's life (see _numpy_buffer)
            self._arbiters = arbiters
            self._free_arrays = lambda: None
        self._robot_contacts = np.zeros(self.n_slots, dtype=np.int64)
        self._wall_contacts = np.zeros(self.n_slots, dtype=np.int64)
        self._rebuild_rows()

    # ------------------------------------------------------------------ structure

    @staticmethod
    def _add_walls(space: pymunk.Space, width: float, height: float) -> list[pymunk.Body]:
        t = WALL_HALF_THICKNESS
        lines = [  # segment centre lines, one wall thickness outside the arena
            ((-t, -t), (width + t, -t)),
            ((width + t, -t), (width + t, height + t)),
            ((width + t, height + t), (-t, height + t)),
            ((-t, height + t), (-t, -t)),
        ]
        walls = []
        for a, b in lines:
            body = pymunk.Body(body_type=pymunk.Body.STATIC)
            shape = pymunk.Segment(body, a, b, t)
            shape.friction = _WALL_SHAPE_FRICTION
            shape.elasticity = 0.0
            space.add(body, shape)
            walls.append(body)
        return walls

    def _rebuild_rows(self) -> None:
        """Map slots to batch records; native record order changes on every add/remove."""
        self._read.clear()
        batch.get_space_bodies(self._space, batch.BodyFields.BODY_ID, self._read)
        ids = np.frombuffer(self._read.int_buf(), dtype=np.uintp).astype(np.uint64)
        row_of = {int(i): r for r, i in enumerate(ids)}
        self._n_rows = len(ids)
        self._slots = np.array([s for s, rb in enumerate(self._robots) if rb is not None],
                               dtype=np.int64)
        alive = [self._robots[s] for s in self._slots]
        self._robot_rows = np.array([row_of[rb.body.id] for rb in alive], dtype=np.int64)
        self._control_rows = np.array([row_of[rb.control.id] for rb in alive], dtype=np.int64)
        # nodes for contact counting: robot slots, then walls as n_slots + wall index
        node_ids = np.array([rb.body.id for rb in alive] + [w.id for w in self._walls],
                            dtype=np.uint64)
        node_vals = np.concatenate([self._slots, self.n_slots + np.arange(len(self._walls))])
        order = np.argsort(node_ids)
        self._node_ids = node_ids[order]
        self._node_vals = node_vals[order]
        self._write_arr = np.zeros((self._n_rows, _WRITE_STRIDE), dtype=np.float64)
        self._rows_i = (self._robot_rows.astype(np.intp), self._control_rows.astype(np.intp))
        self._no_command = np.zeros(self._slots.size)
        self._no_accel = np.zeros((self._slots.size, 2))
        self._keys = np.empty(64 + 8 * self._slots.size, dtype=np.int64)
        if self.compiled:
            self._rebuild_compiled()
        else:
            self._write = batch.Buffer()  # its first C array stays with pymunk (~0.7 KB)
            self._write.set_float_buf(self._write_arr.reshape(-1))

    def _rebuild_compiled(self) -> None:
        """The compiled path's structs: batch calls made once, C addresses, header views."""
        h = _handles()
        write = _numpy_buffer(self._write_arr.reshape(-1))
        self._set_bodies = _BatchCall(self._space, _lib.cpSpaceEachBody, h.set_bodies,
                                      _WRITE_FIELDS, write)
        # pymunk appends the substep reads into this array in place: it reallocates a buffer
        # only once it is (nearly) full, so the array has one spare record it never reaches.
        self._read_arr = np.zeros((self._n_rows + 1, _READ_STRIDE), dtype=np.float64)
        read = _numpy_buffer(self._read_arr.reshape(-1))
        self._get_bodies = _BatchCall(self._space, _lib.cpSpaceEachBody, h.get_bodies,
                                      _READ_FIELDS, read)
        self._rec = self._read_arr[: self._n_rows]
        self._state_arr = np.zeros((self._n_rows + 1, _STATE_STRIDE), dtype=np.float64)
        state = _numpy_buffer(self._state_arr.reshape(-1))
        self._get_state = _BatchCall(self._space, _lib.cpSpaceEachBody, h.get_bodies,
                                     _STATE_FIELDS, state)
        self._ptrs = np.array([_address(self._space._space), _address(self._get_bodies._data),
                               _address(self._set_bodies._data),
                               _address(self._get_arbiters._data)], dtype=np.uint64)
        self._read_hdr = _header(self._get_bodies.floats, np.int32)
        self._write_hdr = _header(self._set_bodies.floats, np.int32)
        self._arb_hdr = _header(self._get_arbiters.ints, np.uint64)
        self._n_written = int(self._set_bodies.floats.num)
        self._dirty = True  # Space.step's bookkeeping is due after the next step

    def _check_open(self) -> pymunk.Space:
        if self._space is None:
            raise RuntimeError("World is closed")
        return self._space

    def _check_slots(self, slots: ArrayLike, *, alive: bool) -> NDArray[np.int64]:
        occupied = np.zeros(self.n_slots, dtype=bool)
        occupied[self._slots] = True
        return check_slots(slots, occupied, alive=alive)

    def add(self, slots: ArrayLike, positions: ArrayLike, headings: ArrayLike) -> None:
        """Put robots at rest into empty `slots` (k,) at `positions` (k, 2), `headings` (k,).

        Positions in [m], headings in [rad]. Raises `ValueError` for bad or occupied slots,
        non-finite values, a robot not fully inside the arena, or one overlapping another robot.
        """
        space = self._check_open()
        slots = self._check_slots(slots, alive=False)
        pos, head = check_new_robots(slots, positions, headings, self.robot.radius, self.arena,
                                     self.live().position)
        order = np.argsort(slots)
        for i in order:
            self._robots[slots[i]] = self._make_robot(space, pos[i], float(head[i]))
        self._rebuild_rows()

    def _make_robot(self, space: pymunk.Space, position: NDArray, heading: float) -> _Robot:
        p = self.robot
        holonomic = self.actuation == "holonomic"
        moment = math.inf if holonomic else pymunk.moment_for_circle(p.mass, 0.0, p.radius)
        body = pymunk.Body(p.mass, moment)
        body.position = float(position[0]), float(position[1])
        body.angle = heading
        shape = pymunk.Circle(body, p.radius)
        shape.friction = _ROBOT_SHAPE_FRICTION
        shape.elasticity = 0.0
        control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        control.position = body.position
        control.angle = heading
        pivot = pymunk.PivotJoint(control, body, (0.0, 0.0), (0.0, 0.0))
        pivot.max_bias = 0.0
        drive_accel = HOLONOMIC_DRIVE_MARGIN * p.max_accel if holonomic else DRIVE_ACCEL
        pivot.max_force = p.mass * drive_accel
        joints: tuple[pymunk.Constraint, ...] = (pivot,)
        if not holonomic:  # an infinite moment needs no gear (and would make it singular)
            gear = pymunk.GearJoint(control, body, 0.0, 1.0)
            gear.max_bias = 0.0
            gear.max_force = moment * TURN_ACCEL
            joints = (pivot, gear)
        space.add(body, shape, control, *joints)
        return _Robot(body, control, shape, joints)

    def remove(self, slots: ArrayLike) -> None:
        """Take the robots in occupied `slots` (k,) out of the world."""
        space = self._check_open()
        slots = self._check_slots(slots, alive=True)
        for s in np.sort(slots):
            rb = self._robots[s]
            space.remove(*rb.joints, rb.shape, rb.body, rb.control)
            self._robots[s] = None
            self._robot_contacts[s] = 0
            self._wall_contacts[s] = 0
        self._rebuild_rows()

    # ------------------------------------------------------------------ stepping

    def _check_commands(self, commands: ArrayLike) -> NDArray[np.float64]:
        return check_commands(commands, self.n_slots, self._slots)

    def step(self, commands: ArrayLike) -> None:
        """Advance one control step with `commands` (n_slots, 2) held for all substeps.

        unicycle: (v [m/s], omega [rad/s]), scaled into the wheel limits if beyond them;
        holonomic: (ax, ay) [m/s^2], norm clipped at `robot.max_accel`. Rows of empty slots are
        ignored. A non-finite command of a robot raises `ValueError` naming its slot, before
        anything moves. pymunk moves bodies before it solves velocities, so during the first
        substep a robot still moves with the previous command.
        """
        self._check_open()
        self.step_live(self._check_commands(commands))

    @property
    def slots(self) -> NDArray[np.int64]:
        """(n,) the occupied slots, ascending (a copy)."""
        return self._slots.copy()

    def step_live(self, live: NDArray[np.float64]) -> None:
        """`step` with commands (n, 2) for the occupied slots only, in `slots` order (same
        units); a non-finite row raises `ValueError` naming its slot, before anything moves."""
        self._check_open()
        live = check_live_commands(live, self._slots)
        dt = self.dt
        write = self._write_arr
        unicycle = self.actuation == "unicycle"
        if unicycle:
            v, omega = wheel_limit(live[:, 0], live[:, 1], self.robot)
        else:
            dv = holonomic_dv(live, self.robot, dt)
            vmax = self.robot.holonomic_max_speed

        robot_rows, control_rows = self._rows_i
        if not unicycle:
            v = omega = self._no_command
        else:
            dv, vmax = self._no_accel, 0.0
        if not self.compiled:
            self._count_contacts(self._public_substeps(unicycle, v, omega, dv, vmax))
            return
        h = _handles()
        keys, n_keys = _run_substeps(
            h.functions, self._ptrs, h.callbacks,
            self._read_hdr, self._write_hdr, self._arb_hdr, self._rec, write, robot_rows,
            control_rows, unicycle, v, omega, dv, vmax, dt, self.substeps,
            self._n_rows * _READ_STRIDE, self._n_written, self._keys, self._node_ids,
            self._node_vals, self.n_slots + len(self._walls))
        if n_keys < 0:
            raise RuntimeError(f"pymunk returned an unexpected body count, expected {self._n_rows}")
        if self._dirty:
            # What Space.step does besides cpSpaceStep, after the step as it does it: drop the
            # mass checks of added bodies (ours are valid by construction) and release the
            # shapes removed before the step. Nothing is ever queued to add/remove later.
            self._space._bodies_to_check.clear()
            self._space._removed_shapes.clear()
            self._dirty = False
        self._keys = keys
        self._count_contacts(keys[:n_keys])

    def drive(self, motion: ArrayLike) -> LiveState:
        """`step_live` with the commands of normalised motion actions `motion` (n, 2) in
        [-1, 1] of the occupied slots (`robot.drive_commands`), then `live()`."""
        motion = check_motion(motion, self._slots.size)
        self.step_live(drive_commands(motion, self.robot, self.actuation))
        return self.live()

    def _public_substeps(self, unicycle: bool, v, omega, dv, vmax) -> NDArray[np.int64]:
        """The substep loop of `_run_substeps` through pymunk.batch's public functions and
        `Space.step`: the same C calls in the same order, so bitwise the same results. Returns
        the contact pair keys."""
        space, dt, write = self._space, self.dt, self._write_arr
        robot_rows, control_rows = self._rows_i
        keys, n_keys = self._keys, 0
        n_nodes = self.n_slots + len(self._walls)
        for _ in range(self.substeps):
            self._read.clear()
            batch.get_space_bodies(space, _READ_FIELDS, self._read)
            rec = np.frombuffer(self._read.float_buf(), dtype=np.float64).reshape(-1, _READ_STRIDE)
            if rec.shape[0] != self._n_rows:
                raise RuntimeError(f"pymunk returned {rec.shape[0]} bodies, expected {self._n_rows}")
            if unicycle:
                _unicycle_substep(rec, write, robot_rows, control_rows, v, omega, dt)
            else:
                _holonomic_substep(rec, write, robot_rows, control_rows, dv, vmax)
            batch.set_space_bodies(space, _WRITE_FIELDS, self._write)
            space.step(dt)
            self._arbiters.clear()
            batch.get_space_arbiters(space, _ARBITER_FIELDS, self._arbiters)
            ids = np.frombuffer(self._arbiters.int_buf(), dtype=np.uintp).astype(np.uint64)
            if ids.size:
                keys, n_keys = _append_pair_keys(ids, keys, n_keys, self._node_ids,
                                                 self._node_vals, n_nodes)
        self._keys = keys
        return keys[:n_keys]

    def _read_state(self) -> NDArray[np.float64]:
        """(rows, 6) records (angle, x, y, vx, vy, w) of every body, in native order."""
        if not self.compiled:
            self._read.clear()
            batch.get_space_bodies(self._space, _STATE_FIELDS, self._read)
            rec = np.frombuffer(self._read.float_buf(), dtype=np.float64)
            n = rec.size // _STATE_STRIDE
            if n != self._n_rows:
                raise RuntimeError(f"pymunk returned {n} bodies, expected {self._n_rows}")
            return rec.reshape(-1, _STATE_STRIDE).copy()
        floats = self._get_state.floats
        floats.num = 0
        self._get_state()
        if floats.num != self._n_rows * _STATE_STRIDE:
            raise RuntimeError(f"pymunk returned {floats.num // _STATE_STRIDE} bodies, "
                               f"expected {self._n_rows}")
        return self._state_arr[: self._n_rows]

    def _count_contacts(self, keys: NDArray[np.int64]) -> None:
        """Per-robot counts of distinct robots and walls touched, from pair keys lo * m + hi."""
        self._robot_contacts[:] = 0
        self._wall_contacts[:] = 0
        if not keys.size:
            return
        m = self.n_slots + len(self._walls)
        key = np.unique(keys)
        lo, hi = key // m, key % m
        rr = hi < self.n_slots
        n = self.n_slots
        self._robot_contacts += np.bincount(lo[rr], minlength=n)[:n]
        self._robot_contacts += np.bincount(hi[rr], minlength=n)[:n]
        self._wall_contacts += np.bincount(lo[~rr], minlength=n)[:n]

    # ------------------------------------------------------------------ reading

    def state(self) -> WorldState:
        """Fresh arrays over all slots (see `WorldState`)."""
        return world_state(self.live(), self.n_slots, self._robot_contacts, self._wall_contacts)

    def live(self) -> LiveState:
        """The live robots' state, rows in slot order (see `LiveState`); cheaper than `state()`."""
        slots = self._slots.copy()
        if self._space is not None and slots.size:
            pos, head, vel, angvel = alive_rows(self._read_state(), self._robot_rows)
        else:
            pos, head, vel, angvel = np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2)), np.zeros(0)
            slots = slots[:0]
        return LiveState(slots=slots, position=pos, heading=head, velocity=vel,
                         angular_velocity=angvel, robot_contacts=self._robot_contacts[slots],
                         wall_contacts=self._wall_contacts[slots])

    def close(self) -> None:
        """Release the pymunk space; idempotent. Afterwards `state()` reports no robots."""
        self._space = None
        self._free_arrays()
        self._robots = [None] * self.n_slots
        self._slots = np.zeros(0, dtype=np.int64)
        self._robot_contacts[:] = 0
        self._wall_contacts[:] = 0
