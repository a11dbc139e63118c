"""Batched closed-curve tracking for training: B arenas x n robots stepped by numba kernels.

Description
-----------
`BatchedSim` holds B independent arenas (default 2.0 m x 1.5 m, walled at [0, W] x [0, H]),
each with one closed curve and n e-puck robots, and steps all of them with one compiled call.
It is the simulator behind `training.batched_vec_env.BatchedCurveVecEnv`; `CurveTrackingEnv`
(pymunk, admission protocol, joins and leaves) stays the reference the policies are evaluated
in. What differs from `CurveTrackingEnv`:

* every robot is admitted to its arena's curve from the start (no admission protocol, no
  messages, no refusals, no joins or leaves): n must be <= the curve's capacity N = L / u_d;
* the rigid-disc physics of `curve_env.disc` (below) instead of pymunk;
* unicycle actuation only; no rendering, no schedule.

Physics: `curve_env.disc.control_step` (its module docstring gives the solver), the kernel the
env's `physics="disc"` backend (`curve_env.disc_world.DiscWorld`) runs too, imported by name.
The unicycle command (v, omega), scaled into the wheel limits (`wheel_limit`), drives it.

Without contacts this is the pymunk world's motion operation for operation: tests/test_batched.py
drives robots with full-speed reversals for 150 steps in both and finds positions, velocities,
observations and reward terms bitwise equal (it allows 1e-9 m). With contacts it is a different
solver (pymunk solves drives and contacts together, has a 0.5 mm slop, friction torques and
counts contacts by arbiters), yet close: pushing, glancing blows, wall slides and corners end
within 0.25 mm of `physics.World` after 3 s (1.35 mm for a robot turning while driven almost
straight into a wall), with the same contact counts. Measured (tests/test_batched.py, 4 x 10
robots driven at full speed into each other, the centre and the corners for 3000 steps):
overlap at most 0.23 mm, no wall penetration (the test allows 1.5 mm). Loops run in a fixed
order with fixed iteration counts, so the same seed and actions give bitwise-identical arrays.

Observations and rewards
------------------------
Per step and robot one compiled call computes what `CurveTrackingEnv._observe` feeds into
`curve_env.observations.build` and `curve_env.rewards.compute`, and `step` then calls those two
functions on all B x n rows at once: so `obs` has the env's layout (`ObsLayout`, the fields of
an admitted robot with an empty inbox: target = assigned = curve 0, refused flags 0, inbox
zeros, uid = the robot's index in its arena) and the rewards are the env's terms (no
messages, so the message term is 0). Projection onto the curve's polyline is warm-started from
the last arc length with the window search of `Curve.project(hint=...)`, falling back to a
global search where the window loses the minimum (and at resets). Ring gaps are those of
`neighbours.ring` among the arena's (all admitted) robots, neighbours those of
`neighbours.nearest` (k nearest within the sensing radius, nearest first, ties by index).
Speed profiles given as knots are interpolated as `Curve.speed_scale`; a callable profile is
tabulated at the curve's vertices first.

Episode End
-----------
Every arena truncates after `max_cycles` control steps and resets itself at once (`step`
returns the final observations separately). Spawns are those of `CurveTrackingEnv._spawn`:
uniform in the arena, at least 2r + 2 cm from each other, uniform headings, drawn from the
arena's own `numpy.random.Generator` (seeded `seed + arena index`; the same seed gives the
poses `CurveTrackingEnv.reset(seed)` spawns).

Limits
------
n <= `MAX_ROBOTS_PER_ARENA` (contacts and neighbours are all pairs within an arena; a grid would
be needed beyond) and n <= every arena's curve capacity; both raise ValueError. The projection
at a reset scans every segment of the curve (about 16 us per robot on the 4,968-point circle:
0.2 s for a reset of 1,024 arenas x 10 robots).
Throughput (`python -m benchmarks.batched`, one core of a shared two-core machine): 600,000 to
710,000 robot-steps/s through the VecEnv at 1,024 arenas x 10 robots.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from curve_env import observations, rewards
from curve_env.config import EnvConfig
from curve_env.curves import Curve
from curve_env.curves.base import (
    _WINDOW,
    _closest_one,
    _locate_one,
    _segment_one,
    _window_one,
)
from curve_env.disc import (  # noqa: F401  (the solver's constants, re-exported by name)
    DRIVE_ACCEL,
    ROBOT_ROBOT_FRICTION,
    ROBOT_WALL_FRICTION,
    TURN_ACCEL,
    control_step,
    drive_params,
)
from curve_env.neighbours import insert_nearest
from curve_env.robot import wheel_limit_one
from curve_env.scenario import SPAWN_CLEARANCE
from curve_env.spaces import ObsLayout
from curve_env.tasks import field_at, load_tasks

MAX_ROBOTS_PER_ARENA = 32
"""robots per arena the all-pairs kernels accept (contacts and neighbours scan every pair)"""
SPAWN_MARGIN = 0.01
"""spawned centres keep r + this from the walls [m], as CurveTrackingEnv._spawn"""


@dataclass
class BatchedStep:
    """What one `BatchedSim.step` produced; rows are arena-major (row = arena * n + robot)."""

    obs: NDArray[np.float32]
    """(B n, D) observations in `ObsLayout` order; first observations of the next episode for
    arenas that truncated in this step"""
    reward: NDArray[np.float64]
    """(B n,) total reward of the step"""
    terms: dict[str, NDArray[np.float64]]
    """reward terms {name: (B n,)} in the config's order (`rewards.RewardWeights`)"""
    truncated: NDArray[np.bool_]
    """(B,) arenas whose episode ended with this step (and that were reset)"""
    final_obs: NDArray[np.float32] | None
    """(B n, D) observations at the end of this step before any reset, None if none ended"""


class BatchedSim:
    """B arenas x n robots tracking one closed curve each; see the module docstring.

    Arguments:
        n_arenas: B >= 1.
        env_config: `curve_env.config.EnvConfig` keys (as `CurveTrackingEnv(**env_config)`);
            `n_robots` is n per arena, `curves` must name one curve unless `arena_curves` is
            given. `schedule`, holonomic actuation and rendering are not supported (ValueError);
            comms settings and `physics` are unused (the batched form always runs the disc
            solver).
        seed: arena b's generator is seeded `seed + b` (None: fresh entropy).
        arena_curves: optional curve specs; arena b tracks `arena_curves[b % len]`.
    """

    def __init__(self, n_arenas: int, env_config: dict[str, Any] | None = None, *,
                 seed: int | None = 0, arena_curves: Sequence[Any] | None = None) -> None:
        if isinstance(n_arenas, bool) or not isinstance(n_arenas, (int, np.integer)) \
                or n_arenas < 1:
            raise ValueError(f"n_arenas must be an integer >= 1, got {n_arenas!r}")
        config = dict(env_config or {})
        if not isinstance(env_config, (dict, type(None))):
            raise ValueError(f"env_config must be a dict of EnvConfig keys, got {env_config!r}")
        cfg = EnvConfig.from_kwargs(**config)
        if cfg.schedule:
            raise ValueError("schedule is not supported by the batched form (fixed robot set)")
        if cfg.actuation != "unicycle":
            raise ValueError(f"actuation must be 'unicycle' in the batched form, "
                             f"got {cfg.actuation!r}")
        if cfg.render_mode is not None:
            raise ValueError(f"render_mode must be None in the batched form, "
                             f"got {cfg.render_mode!r}")
        if cfg.obs_mode != "raw":
            raise ValueError(f"obs_mode must be 'raw' in the batched form, got {cfg.obs_mode!r}")
        if cfg.max_robots != cfg.n_robots:
            raise ValueError(f"max_robots must equal n_robots ({cfg.n_robots}) in the batched "
                             f"form, got {cfg.max_robots}")
        n = cfg.n_robots
        if not 1 <= n <= MAX_ROBOTS_PER_ARENA:
            raise ValueError(f"n_robots must be in [1, {MAX_ROBOTS_PER_ARENA}] per arena, got {n}")
        if arena_curves is None:
            if len(cfg.curves) != 1:
                raise ValueError(f"curves must name one curve per arena, got {len(cfg.curves)}; "
                                 "pass arena_curves=[...] for different curves per arena")
            specs = [cfg.curves[0]]
        else:
            specs = list(arena_curves)
            if not specs:
                raise ValueError("arena_curves must hold at least one curve")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))
                                 or seed < 0):
            raise ValueError(f"seed must be an integer >= 0 or None, got {seed!r}")
        self.cfg = cfg
        self.n_arenas = int(n_arenas)
        self.n_robots = n
        self.n_rows = self.n_arenas * n
        self.max_cycles = cfg.max_cycles
        tasks = load_tasks(specs, cfg)
        self.curves: tuple[Curve, ...] = tasks.curves
        self.lengths, self.capacities, self.spacings = tasks.lengths, tasks.capacities, tasks.spacings
        self.fields = tasks.fields
        for c, cap in zip(self.curves, self.capacities):
            if n > cap:
                raise ValueError(f"n_robots={n} exceeds the capacity N={cap} of curve {c.name!r} "
                                 "(every robot is admitted in the batched form)")
        self.arena_curve = np.arange(self.n_arenas, dtype=np.int64) % len(self.curves)
        self.layout = ObsLayout.for_config(cfg, tasks)
        self._pack_curves()
        self._allocate()
        self._rngs = [np.random.default_rng(None if seed is None else seed + b)
                      for b in range(self.n_arenas)]
        self._ready = False

    # ------------------------------------------------------------------ construction
    def _pack_curves(self) -> None:
        """Concatenate every curve's polyline arrays; curve c owns rows voff[c]:voff[c + 1]
        (and arc rows voff[c] + c : voff[c + 1] + c + 1)."""
        cs = self.curves
        m = np.array([len(c.vertices) for c in cs], dtype=np.int64)
        self._voff = np.concatenate([[0], np.cumsum(m)]).astype(np.int64)
        cat = np.concatenate
        self._vx = cat([c._vx for c in cs])
        self._vy = cat([c._vy for c in cs])
        self._sx = cat([c._sx for c in cs])
        self._sy = cat([c._sy for c in cs])
        self._seglen = cat([c._seglen for c in cs])
        self._inv_len2 = cat([c._inv_len2 for c in cs])
        self._vtan = np.ascontiguousarray(cat([c._vtan for c in cs]))
        self._dir = np.ascontiguousarray(cat([c._dir for c in cs]))
        self._vcurv = cat([c._vcurv for c in cs])
        self._arc = cat([np.asarray(c.arc) for c in cs])
        self._orient = np.array([float(c.orientation) for c in cs])
        # speed profiles as numpy's periodic np.interp extends them: (xp[-1] - L, xp, xp[0] + L)
        xps, fps, poff = [], [], [0]
        for c in cs:
            if c._profile_fn is not None:
                u = np.asarray(c.arc[:-1])
                xp, fp = u, c.speed_scale(u)
            elif c._profile_u is not None:
                xp, fp = c._profile_u, c._profile_s
            else:
                xp = fp = np.zeros(0)
            if xp.size:
                xp = np.asarray(xp, dtype=np.float64) % c.length
                order = np.argsort(xp)
                xp, fp = xp[order], np.asarray(fp, dtype=np.float64)[order]
                xp = np.concatenate((xp[-1:] - c.length, xp, xp[0:1] + c.length))
                fp = np.concatenate((fp[-1:], fp, fp[0:1]))
            xps.append(xp)
            fps.append(fp)
            poff.append(poff[-1] + xp.size)
        self._pxp = cat(xps).astype(np.float64)
        self._pfp = cat(fps).astype(np.float64)
        self._poff = np.asarray(poff, dtype=np.int64)

    def _allocate(self) -> None:
        B, n, N = self.n_arenas, self.n_robots, self.n_rows
        K, P, lay = self.cfg.n_neighbours, len(self.cfg.preview_distances), self.layout
        self.position = np.zeros((B, n, 2))
        self.angle = np.zeros((B, n))  # unwrapped body angle [rad], as pymunk keeps it
        self.velocity = np.zeros((B, n, 2))
        self.angular_velocity = np.zeros((B, n))
        self.cycle = np.zeros(B, dtype=np.int64)
        self._hint = np.zeros((B, n))
        self._hinted = np.zeros(B, dtype=np.bool_)
        self.robot_contacts = np.zeros(N, dtype=np.int64)
        self.wall_contacts = np.zeros(N, dtype=np.int64)
        self.heading = np.zeros(N)
        self.u = np.zeros(N)
        self.curve_distance = np.zeros((N, 1))
        self.curve_point = np.zeros((N, 1, 2))
        self.tangent = np.zeros((N, 2))
        self.curvature = np.zeros(N)
        self.preview = np.zeros((N, P, 2))
        self.desired_speed = np.zeros(N)
        self.ring_gap = np.zeros((N, 2))
        self.ring_uid = np.zeros((N, 2), dtype=np.int64)
        self.has_ring = np.zeros(N, dtype=np.bool_)
        self.neighbour_rows = np.zeros((N, K), dtype=np.int64)
        self.along_speed = np.zeros(N)
        self.contacts = np.zeros(N)
        self._ds = np.asarray(self.cfg.preview_distances, dtype=np.float64)
        self._uid = np.tile(np.arange(n, dtype=np.int64), B)
        self._zero_i = np.zeros(N, dtype=np.int64)
        self._spacing = self.spacings[np.repeat(self.arena_curve, n)]
        self._refused = np.zeros((N, 1), dtype=np.bool_)
        self._inbox = np.zeros((N, lay.n_inbox, 7), dtype=np.float32)
        self._admitted = np.ones(N, dtype=np.bool_)
        self._sent = np.zeros(N)
        self._commands = np.zeros((B, n, 2))
        self._all = np.ones(B, dtype=np.bool_)
        robot = self.cfg.robot
        self._robot = np.array([robot.radius, robot.max_speed, robot.max_omega,
                                0.5 * robot.axle_length])
        dt = self.cfg.control_dt / self.cfg.substeps
        self.dt = dt
        self._physics = drive_params(self.cfg.arena[0], self.cfg.arena[1], dt, False,
                                     robot.max_accel, robot.holonomic_max_speed)

    # ------------------------------------------------------------------ episodes
    def reset(self, seeds: int | Sequence[int | None] | None = None) -> NDArray[np.float32]:
        """Start a new episode in every arena; returns the first observations (B n, D).

        `seeds`: None (each arena continues its generator), an int s (arena b reseeded s + b),
        or one int-or-None per arena.
        """
        if seeds is None:
            per = [None] * self.n_arenas
        elif isinstance(seeds, (int, np.integer)) and not isinstance(seeds, bool):
            per = [int(seeds) + b for b in range(self.n_arenas)]
        else:
            per = list(seeds)
            if len(per) != self.n_arenas:
                raise ValueError(f"seeds must hold {self.n_arenas} entries, got {len(per)}")
        for b, s in enumerate(per):
            if s is not None:
                if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0:
                    raise ValueError(f"seeds[{b}] must be an integer >= 0 or None, got {s!r}")
                self._rngs[b] = np.random.default_rng(int(s))
        self._reset_arenas(np.arange(self.n_arenas))
        self._ready = True
        return self.observations()

    def _reset_arenas(self, arenas: NDArray[np.int64]) -> None:
        """Spawn fresh robots in `arenas` and measure them (velocities and contacts zero)."""
        n, r = self.n_robots, self.cfg.robot.radius
        w, h = self.cfg.arena
        lo = (r + SPAWN_MARGIN, r + SPAWN_MARGIN)
        hi = (w - r - SPAWN_MARGIN, h - r - SPAWN_MARGIN)
        min_d = 2 * r + SPAWN_CLEARANCE
        mask = np.zeros(self.n_arenas, dtype=np.bool_)
        for b in arenas:
            rng = self._rngs[b]
            placed = np.zeros((n, 2))
            count = 0
            for _ in range(200):  # CurveTrackingEnv._spawn, draw for draw
                count = _accept(rng.uniform(lo, hi, size=(64, 2)), placed, count, min_d)
                if count == n:
                    break
            if count < n:
                raise ValueError(f"could not place {n} robots clear of the others in the arena")
            self.position[b] = placed
            self.angle[b] = rng.uniform(-np.pi, np.pi, size=n)
            mask[b] = True
        self._clear(mask)
        self._run(mask, False)

    def _clear(self, mask: NDArray[np.bool_]) -> None:
        self.velocity[mask] = 0.0
        self.angular_velocity[mask] = 0.0
        self.cycle[mask] = 0
        self._hinted[mask] = False
        rows = np.repeat(mask, self.n_robots)
        self.robot_contacts[rows] = 0
        self.wall_contacts[rows] = 0

    def set_poses(self, arena: int, positions: ArrayLike, headings: ArrayLike) -> None:
        """Put arena `arena`'s robots at rest at `positions` (n, 2) [m], `headings` (n,) [rad]
        (its step count is kept); observations are measured anew."""
        if isinstance(arena, bool) or not isinstance(arena, (int, np.integer)) \
                or not 0 <= arena < self.n_arenas:
            raise ValueError(f"arena must be an index in [0, {self.n_arenas}), got {arena!r}")
        n, r = self.n_robots, self.cfg.robot.radius
        pos = np.asarray(positions, dtype=np.float64)
        head = np.asarray(headings, dtype=np.float64)
        if pos.shape != (n, 2) or head.shape != (n,):
            raise ValueError(f"positions must have shape ({n}, 2) and headings ({n},), "
                             f"got {pos.shape} and {head.shape}")
        if not (np.isfinite(pos).all() and np.isfinite(head).all()):
            raise ValueError("positions and headings must be finite")
        w, h = self.cfg.arena
        if (pos < r).any() or (pos[:, 0] > w - r).any() or (pos[:, 1] > h - r).any():
            raise ValueError("every robot must lie inside the arena")
        d = np.hypot(*(pos[:, None, :] - pos[None, :, :]).transpose(2, 0, 1))
        if n > 1 and d[np.triu_indices(n, 1)].min() < 2 * r:
            raise ValueError("robots overlap")
        self.position[arena] = pos
        self.angle[arena] = head
        mask = np.zeros(self.n_arenas, dtype=np.bool_)
        mask[arena] = True
        cycle = self.cycle[arena]
        self._clear(mask)
        self.cycle[arena] = cycle
        self._run(mask, False)

    # ------------------------------------------------------------------ stepping
    def _check_actions(self, actions: ArrayLike) -> NDArray[np.float64]:
        B, n = self.n_arenas, self.n_robots
        try:
            a = np.asarray(actions)
        except (TypeError, ValueError) as err:
            raise ValueError(f"actions are not an array of numbers: {err}") from None
        if a.shape not in ((B * n, 2), (B, n, 2)):
            raise ValueError(f"actions must have shape ({B * n}, 2) or ({B}, {n}, 2), "
                             f"got {a.shape}")
        if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer)):
            raise ValueError(f"actions must be real numbers, got dtype {a.dtype}")
        a = a.reshape(B, n, 2).astype(np.float64)
        if not np.isfinite(a).all():
            b, i = np.argwhere(~np.isfinite(a).all(axis=2))[0]
            raise ValueError(f"arena {b}, robot {i}: non-finite action {a[b, i].tolist()}")
        return a

    def step(self, actions: ArrayLike) -> BatchedStep:
        """Advance every arena one control step with motion `actions` (B n, 2) or (B, n, 2) in
        [-1, 1] (v / v_max, omega / omega_max; clipped); arenas at `max_cycles` reset."""
        if not self._ready:
            raise ValueError("call reset() before step()")
        self._commands[...] = self._check_actions(actions)
        self._run(self._all, True)
        self.cycle += 1
        obs = self.observations()
        total, terms = self.rewards()
        truncated = self.cycle >= self.max_cycles
        final = None
        if truncated.any():
            final = obs
            self._reset_arenas(np.flatnonzero(truncated))
            obs = self.observations()
        return BatchedStep(obs=obs, reward=total, terms=terms, truncated=truncated,
                           final_obs=final)

    def _run(self, mask: NDArray[np.bool_], physics: bool) -> None:
        _advance(mask, physics, self.cfg.substeps, self._robot, self._physics,
                 self.cfg.sensing_radius, self.position, self.angle, self.velocity,
                 self.angular_velocity,                 self._commands, self.robot_contacts, self.wall_contacts,
                 self.arena_curve, self._voff, self._arc, self._vx, self._vy, self._sx, self._sy,
                 self._seglen, self._inv_len2, self._vtan, self._dir, self._vcurv, self.lengths,
                 self._orient, self._poff, self._pxp, self._pfp, self._ds, self.cfg.desired_speed,
                 self._hint, self._hinted, self.heading, self.u, self.curve_distance,
                 self.curve_point, self.tangent, self.curvature, self.preview,
                 self.desired_speed, self.ring_gap, self.ring_uid, self.has_ring,
                 self.neighbour_rows, self.along_speed, self.contacts)

    # ------------------------------------------------------------------ reading
    def observations(self) -> NDArray[np.float32]:
        """(B n, D) observations of the current state, `curve_env.observations.build`."""
        N = self.n_rows
        position = self.position.reshape(N, 2)
        field_f, field_grad = field_at(self.fields, np.repeat(self.arena_curve, self.n_robots),
                                       position)
        inp = observations.ObsInputs(
            uid=self._uid, position=position, heading=self.heading,
            velocity=self.velocity.reshape(N, 2),
            angular_velocity=self.angular_velocity.reshape(N), target=self._zero_i,
            assigned=self._zero_i, distance=self.curve_distance.reshape(N),
            point=self.curve_point.reshape(N, 2), tangent=self.tangent,
            curvature=self.curvature, desired_speed=self.desired_speed, spacing=self._spacing,
            ring_gap=self.ring_gap, ring_uid=self.ring_uid, preview=self.preview,
            neighbour_rows=self.neighbour_rows, curve_distance=self.curve_distance,
            curve_point=self.curve_point, refused=self._refused, inbox=self._inbox,
            implicit_f=field_f, implicit_grad=field_grad,
        )
        return observations.build(inp, self.layout)

    def rewards(self) -> tuple[NDArray[np.float64], dict[str, NDArray[np.float64]]]:
        """Total (B n,) and terms of the last step, `curve_env.rewards.compute`."""
        total, terms = rewards.compute(self.cfg.reward, rewards.RewardInputs(
            admitted=self._admitted, distance=self.curve_distance.reshape(self.n_rows),
            spacing=self._spacing, ring_gap=self.ring_gap, has_ring=self.has_ring,
            along_speed=self.along_speed, desired_speed=self.desired_speed,
            max_speed=self.cfg.robot.max_speed, contacts=self.contacts, sent=self._sent))
        return total, dict(zip(self.cfg.reward, terms))


# ---------------------------------------------------------------------- compiled kernels
@numba.njit(cache=True)
def _accept(cand, placed, count, min_d):  # pragma: no cover
    """Greedily accept candidates (64, 2) at least `min_d` from every placed one (as
    CurveTrackingEnv._spawn); returns the new count."""
    k = placed.shape[0]
    for c in range(cand.shape[0]):
        px, py = cand[c, 0], cand[c, 1]
        ok = True
        if count > 0:
            best = math.inf
            for q in range(count):
                best = min(best, math.hypot(placed[q, 0] - px, placed[q, 1] - py))
            ok = best >= min_d
        if ok:
            placed[count, 0], placed[count, 1] = px, py
            count += 1
            if count == k:
                break
    return count


@numba.njit(cache=True)
def _arena_commands(b, robot, cmd, out):  # pragma: no cover
    """Arena b's motion actions in [-1, 1] (clipped) as unicycle commands within the wheel
    limits (the env scales them once, the pymunk world once more) into `out` (n, 2)."""
    max_speed, max_omega, half_axle = robot[1], robot[2], robot[3]
    for i in range(out.shape[0]):
        v = min(max(cmd[b, i, 0], -1.0), 1.0) * max_speed
        w = min(max(cmd[b, i, 1], -1.0), 1.0) * max_omega
        v, w = wheel_limit_one(v, w, max_speed, half_axle)
        out[i, 0], out[i, 1] = wheel_limit_one(v, w, max_speed, half_axle)


@numba.njit(cache=True)
def _project_one(px, py, hint, hinted, arc, vx, vy, sx, sy, seglen, inv_len2, vtan,
                 length):  # pragma: no cover
    """Segment and fraction of the closest point: `Curve.project`'s window search around the
    hint, or (no hint, small curve, or window lost) a global scan, ties to the lowest segment."""
    m = seglen.shape[0]
    if hinted and m > 2 * _WINDOW + 1:
        s, t, lost = _window_one(px, py, hint, arc, vx, vy, sx, sy, seglen, inv_len2, vtan, length)
        if not lost:
            return s, t
    best_d2, best_s, best_t = math.inf, 0, 0.0
    for s in range(m):
        t, d2 = _segment_one(px, py, s, vx, vy, sx, sy, inv_len2)
        if d2 < best_d2:
            best_d2, best_s, best_t = d2, s, t
    return best_s, best_t


@numba.njit(cache=True, inline="always")
def _interp(x, xp, fp):  # pragma: no cover
    """numpy's np.interp for one x inside [xp[0], xp[-1]] (xp ascending)."""
    last = xp.shape[0] - 1
    if x >= xp[last]:
        return fp[last]
    lo, hi = 0, last
    while hi - lo > 1:  # xp[lo] <= x < xp[hi]
        mid = (lo + hi) >> 1
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    slope = (fp[hi] - fp[lo]) / (xp[hi] - xp[lo])
    res = slope * (x - xp[lo]) + fp[lo]
    if math.isnan(res):
        res = slope * (x - xp[hi]) + fp[hi]
        if math.isnan(res) and fp[lo] == fp[hi]:
            res = fp[lo]
    return res


@numba.njit(cache=True)
def _measure_arena(b, ring_order, ring_u, best, pos, ang, vel, rc_arena, wc_arena, robot_contacts,
                   wall_contacts, arena_curve, voff, arc_all, vx_all, vy_all, sx_all, sy_all,
                   seglen_all, inv_len2_all, vtan_all, dir_all, vcurv_all, lengths, orient,
                   poff, pxp, pfp, ds, desired, sensing, hint, hinted, heading, u_out, dist_out,
                   point_out, tangent_out, curv_out, preview_out, desired_out, ring_gap,
                   ring_uid, has_ring, nb_rows, along, contacts):  # pragma: no cover
    """Projection, curve fields, ring gaps, neighbours and contact counts of arena b's robots
    (the quantities CurveTrackingEnv._observe computes for admitted robots)."""
    n = pos.shape[1]
    c = arena_curve[b]
    o, e = voff[c], voff[c + 1]
    m = e - o
    arc = arc_all[o + c:e + c + 1]
    vx, vy, sx, sy = vx_all[o:e], vy_all[o:e], sx_all[o:e], sy_all[o:e]
    seglen, inv_len2 = seglen_all[o:e], inv_len2_all[o:e]
    vtan, direc, vcurv = vtan_all[o:e], dir_all[o:e], vcurv_all[o:e]
    length, orientation = lengths[c], orient[c]
    xp, fp = pxp[poff[c]:poff[c + 1]], pfp[poff[c]:poff[c + 1]]
    two_pi = 2.0 * math.pi
    base = b * n
    for i in range(n):
        r = base + i
        px, py = pos[b, i, 0], pos[b, i, 1]
        wrapped = (ang[b, i] + math.pi) % two_pi - math.pi
        heading[r] = wrapped - two_pi if wrapped >= math.pi else wrapped
        rc, wc = rc_arena[i], wc_arena[i]
        robot_contacts[r], wall_contacts[r] = rc, wc
        contacts[r] = float(rc + wc)
        # Curve._projection (curves/base.py _closest), one point
        s, t = _project_one(px, py, hint[b, i], hinted[b], arc, vx, vy, sx, sy, seglen,
                            inv_len2, vtan, length)
        u, qx, qy, dist_out[r, 0], tx, ty = _closest_one(px, py, s, t, arc, vx, vy, sx, sy,
                                                         seglen, direc, vtan, length, orientation)
        point_out[r, 0, 0], point_out[r, 0, 1] = qx, qy
        tangent_out[r, 0], tangent_out[r, 1] = tx, ty
        u_out[r] = u
        hint[b, i] = u
        # Curve.curvature_and_points and speed_scale
        k, f = _locate_one(u, arc, seglen, length)
        k1 = k + 1 if k + 1 < m else 0
        curv_out[r] = (1.0 - f) * vcurv[k] + f * vcurv[k1]
        for q in range(ds.shape[0]):
            k, f = _locate_one(u + ds[q], arc, seglen, length)
            preview_out[r, q, 0] = vx[k] + f * sx[k]
            preview_out[r, q, 1] = vy[k] + f * sy[k]
        scale = 1.0 if xp.shape[0] == 0 else _interp(u % length, xp, fp)
        desired_out[r] = desired * scale
        along[r] = vel[b, i, 0] * tx + vel[b, i, 1] * ty
    hinted[b] = True
    # neighbours.ring: every robot admitted; members sorted by u (stable insertion sort)
    for i in range(n):
        ui = u_out[base + i]
        q = i
        while q > 0 and ring_u[q - 1] > ui:
            ring_u[q] = ring_u[q - 1]
            ring_order[q] = ring_order[q - 1]
            q -= 1
        ring_u[q] = ui
        ring_order[q] = i
    for i in range(n):
        r = base + i
        if n == 1:
            ring_gap[r, 0] = ring_gap[r, 1] = length
            ring_uid[r, 0] = ring_uid[r, 1] = -1
            has_ring[r] = False
            continue
        ui = u_out[r]
        right, left = 0, 0
        for q in range(n):  # searchsorted right / left
            if ring_u[q] <= ui:
                right += 1
            if ring_u[q] < ui:
                left += 1
        a, bh = ring_order[right % n], ring_order[(left - 1) % n]
        ring_uid[r, 0], ring_uid[r, 1] = a, bh
        ring_gap[r, 0] = (u_out[base + a] - ui) % length
        ring_gap[r, 1] = (ui - u_out[base + bh]) % length
        has_ring[r] = True
    # neighbours.nearest: k nearest strictly within the sensing radius, ties by index
    kk = nb_rows.shape[1]
    r2 = sensing * sensing
    for i in range(n):
        r = base + i
        found = 0
        for q in range(kk):
            nb_rows[r, q] = -1
        for j in range(n):
            if j == i:
                continue
            dx, dy = pos[b, j, 0] - pos[b, i, 0], pos[b, j, 1] - pos[b, i, 1]
            d2 = dx * dx + dy * dy
            if not d2 < r2:
                continue
            found = insert_nearest(best, nb_rows[r], found, d2, base + j)


@numba.njit(cache=True)
def _advance(mask, physics, substeps, robot, phys, sensing, pos, ang, vel, angvel, cmd,
             robot_contacts,
             wall_contacts, arena_curve, voff, arc, vx, vy, sx, sy, seglen, inv_len2, vtan,
             direc, vcurv, lengths, orient, poff, pxp, pfp, ds, desired, hint, hinted, heading,
             u_out, dist_out, point_out, tangent_out, curv_out, preview_out, desired_out,
             ring_gap, ring_uid, has_ring, nb_rows, along, contacts):  # pragma: no cover
    """For every arena in `mask`: one control step of physics (if `physics`), then measure."""
    n = pos.shape[1]
    pairs = n * (n - 1) // 2 + 1
    near = np.zeros((pairs, 2), dtype=np.int64)
    cand = np.zeros((pairs, 2), dtype=np.int64)
    hit = np.zeros(pairs, dtype=np.uint8)
    log = np.zeros(pairs, dtype=np.int64)
    ref = np.zeros((n, 2))
    wbits = np.zeros(n, dtype=np.uint8)
    rc = np.zeros(n, dtype=np.int64)
    wc = np.zeros(n, dtype=np.int64)
    commands = np.zeros((n, 2))
    drive = np.zeros((n, 5))
    ring_order = np.zeros(n, dtype=np.int64)
    ring_u = np.zeros(n)
    best = np.zeros(max(nb_rows.shape[1], 1))
    for b in range(pos.shape[0]):
        if not mask[b]:
            continue
        if physics:
            _arena_commands(b, robot, cmd, commands)
            near, cand, hit, log = control_step(substeps, robot[0], phys, pos[b], ang[b],
                                                vel[b], angvel[b], commands, near, cand, hit,
                                                log, ref, wbits, drive, rc, wc)
        else:
            rc[:] = 0
            wc[:] = 0
        _measure_arena(b, ring_order, ring_u, best, pos, ang, vel, rc, wc,
                       robot_contacts, wall_contacts, arena_curve, voff, arc, vx, vy, sx, sy,
                       seglen, inv_len2, vtan, direc, vcurv, lengths, orient, poff, pxp, pfp,
                       ds, desired, sensing, hint, hinted, heading, u_out, dist_out, point_out,
                       tangent_out, curv_out, preview_out, desired_out, ring_gap, ring_uid,
                       has_ring, nb_rows, along, contacts)
