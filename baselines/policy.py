"""ReferencePolicy: the paper's controller and admission protocol acting through the env's API.

    env = curve_env.parallel_env(curves="circle", n_robots=6)
    policy = ReferencePolicy(env, preset="epuck")      # or "paper", or a baselines.Preset
    obs, infos = env.reset(seed=0)
    policy.reset()
    while env.agents:
        obs, rew, term, trunc, infos = env.step(policy(obs))

Each robot acts from its own observation (curve point, tangent, curvature, desired speed, ring
gaps and ring neighbours, preview points, neighbour slots, curve slots, inbox, and an implicit
curve's own f and grad f), the static configuration (robot limits, control period, preview
distances, claim tolerance, the number of curves, their point spacing for omega given in
points, their direction of travel and which of them are implicit) and its own protocol memory
(`baselines.admission.RobotProtocol`). Nothing is random: the same observations give the same
actions.

`fast=True` (the default) runs the protocol, the laws and the action encoding of all robots in
one compiled call per step (`baselines.fastpath`, the protocol memory in arrays); `fast=False`
runs every robot through its `RobotProtocol` object and the numpy laws of `baselines.controller`.
Both give the same actions (`tests/test_reference_fastpath.py`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from baselines import controller as law
from baselines import fastpath
from baselines.admission import APPROACH, CLEAR, HOLD, SLIDE, TRACK, RobotProtocol, View, in_reach
from baselines.arenas import ArenaStates, arenas_step
from baselines.presets import BUS_RULES, Preset, get, hop_timeout


class ReferencePolicy:
    """The reference controller for all robots of `env` (a `CurveTrackingEnv`)."""

    def __init__(self, env, preset: str | Preset = "epuck", fast: bool = True) -> None:
        self.env = env
        # compiled path (True) or RobotProtocol objects and numpy (False); change it only
        # before `reset`: the two keep their protocol memory apart
        self.fast = bool(fast)
        cfg = env.cfg
        if cfg.obs_mode != "raw":
            raise ValueError(f"ReferencePolicy reads raw observations: the env's obs_mode must be "
                             f"'raw', got {cfg.obs_mode!r}")
        self.preset = hop_timeout(_with_protocol(get(preset), cfg.protocol), cfg.control_dt,
                                  cfg.message_delay, cfg.message_loss)
        self.robot = cfg.robot
        self.actuation = cfg.actuation
        self.dt = float(cfg.control_dt)
        self.layout = env.layout
        self.codec = env.codec
        self.n_curves = len(env.curves)
        self.preview_arc = np.asarray(cfg.preview_distances, dtype=np.float64)
        self.nominal_speed = float(cfg.desired_speed)
        self.claim_tolerance = float(cfg.claim_tolerance)
        holonomic = cfg.actuation == "holonomic"
        self.top_speed = self.robot.holonomic_max_speed if holonomic else self.robot.max_speed
        # per curve: mean point spacing h = L / M [m] (the paper's omega counts points), the
        # sign of travel (+1 counter-clockwise: the sign of the implicit law's omega) and whether
        # it has a field f of its own (an implicit curve)
        self.curve_info = np.array([
            (c.length / len(c.vertices), float(c.orientation), float(field is not None))
            for c, field in zip(env.curves, env.fields)])
        # each curve's N = L / u_d: robots know their tasks (the paper's assumption 3)
        self.capacities = np.asarray(env.capacities, dtype=np.int64)
        self.comm_radius = float(cfg.comm_radius)
        self._offsets = fastpath.offsets(self.layout)
        self._configured = None  # the preset the kernels' configuration was packed from
        self.reset()

    def reset(self) -> None:
        """Forget all protocol memory (call after `env.reset`)."""
        self._protocols: dict[int, RobotProtocol] = {}  # fast=False
        self._state = fastpath.ProtocolState(self.codec.max_robots, self.n_curves)  # fast=True
        self._scratch = _scratch(0)
        self._no_uids = np.empty(0, dtype=np.int64)
        self._step = 0
        self._arenas: ArenaStates | None = None  # a batched env's, one memory per arena
        self._arena_steps = np.zeros(0, dtype=np.int64)
        self._episodes: NDArray[np.int64] | None = None  # the env's `episodes` they belong to

    def protocol_uids(self) -> list[int]:
        """uids of the robots whose protocol memory the policy holds (the robots of the last call)."""
        if self.fast:
            return self._state.uids().tolist()
        return sorted(self._protocols)

    def __call__(self, obs: dict[str, NDArray] | NDArray) -> dict[str, NDArray] | NDArray:
        """Actions {agent: (9,) float32} for the alive agents among `obs` (leavers are skipped);
        for a batched env (`curve_env.batched_env`), (B, S, 9) from observations (B, S, D)."""
        if not isinstance(obs, dict):
            return self.act_arenas(obs)
        alive = set(getattr(self.env, "agents", obs.keys()))
        names = list(obs)
        if alive.issuperset(names):
            rows = list(obs.values())
        else:
            names = [a for a in names if a in alive]
            rows = [obs[a] for a in names]
        if not names:
            self._step += 1
            return {}
        # one concatenate is cheaper than np.stack's per-row views
        arr = np.concatenate(rows).reshape(len(names), self.layout.size)
        if arr.dtype != np.float32:
            arr = arr.astype(np.float32)
        return dict(zip(names, self.act(arr)))

    # ------------------------------------------------------------------ batched
    def act_arenas(self, obs: NDArray) -> NDArray[np.float32]:
        """(B, S, 9) actions of a batched env's robots (its `alive` slots; zeros elsewhere) from
        observations (B, S, D), in one compiled call (`baselines.arenas`). Each arena keeps its
        own protocol memory (uids are slots of its arena), forgotten when the env starts the
        arena's next episode (`episodes`), so arena b acts as this policy would on the single
        env of that arena's episode."""
        env = self.env
        if not self.fast:
            raise ValueError("fast: a batched env needs the compiled path (fast=True)")
        alive = env.alive
        obs = np.asarray(obs)
        if obs.shape != alive.shape + (self.layout.size,):
            raise ValueError(f"obs must have shape {alive.shape + (self.layout.size,)}, got "
                             f"{obs.shape}")
        if obs.dtype != np.float32:
            obs = obs.astype(np.float32)
        n_arenas, n_slots = alive.shape
        if self._episodes is None or self._arena_steps.size != n_arenas:
            self._arenas = ArenaStates(n_arenas, self.codec.max_robots, self.n_curves)
            self._arena_steps = np.zeros(n_arenas, dtype=np.int64)
            self._arena_scratch = (np.empty((n_arenas, n_slots), dtype=np.int64),
                                   np.empty((n_arenas, n_slots), dtype=np.int64),
                                   np.empty((n_arenas, n_slots, 6), dtype=np.int64))
            self._episodes = env.episodes.copy()
        fresh = np.flatnonzero(env.episodes != self._episodes)
        if fresh.size:
            self._arenas.forget(fresh)
            self._arena_steps[fresh] = 0
            self._episodes = env.episodes.copy()
        if self._configured is not self.preset:
            self._icfg, self._fcfg, self._bins = fastpath.config(self)
            self._configured = self.preset
        now = self._arena_steps * self.dt
        self._arena_steps += 1
        st = self._arenas
        out = np.zeros((n_arenas, n_slots, 9), dtype=np.float32)
        b = row = 0
        while True:
            b, row = arenas_step(
                obs, alive, now, b, row, self._offsets, self._icfg, self._fcfg, self._bins,
                self.curve_info, self.preview_arc, self.capacities, st.ints, st.times,
                st.refused, st.outbox, st.passed, st.passed_t, st.off, st.off_t, st.res,
                *self._arena_scratch, out)
            if b == -1:
                return out
            if row < 0:
                raise ValueError(f"arena {b}: a uid outside [0, {self.codec.max_robots})")
            st.grow(2 * st.capacity)

    def act(self, obs: NDArray, uids: NDArray | None = None) -> NDArray[np.float32]:
        """(n, 9) actions for observations (n, D) of the robots with uids (n,) (by default the
        uid in each observation's status field); one call per step."""
        now = self._step * self.dt
        self._step += 1
        obs = np.asarray(obs)
        if obs.dtype != np.float32 and obs.dtype != np.float64:
            obs = obs.astype(np.float64)
        if uids is not None:
            uids = np.asarray(uids, dtype=np.int64)
        elif not self.fast:
            uids = obs[:, self.layout["status"]][:, 1].round().astype(np.int64)
        if not self.fast:
            return self._act_per_robot(np.asarray(obs, dtype=np.float64), uids, now)
        if uids is None:
            uids = self._no_uids  # the kernel reads them from the observations
        return self._fast(obs, uids, now, self._state)

    def _fast(self, obs: NDArray, uids: NDArray[np.int64], now: float,
              state: fastpath.ProtocolState) -> NDArray[np.float32]:
        """The compiled protocol, laws and encoding for observations (n, D) with protocol
        memory `state` at time `now` [s] (`uids` empty: from the observations)."""
        if self._configured is not self.preset:
            self._icfg, self._fcfg, self._bins = fastpath.config(self)
            self._configured = self.preset
        n = obs.shape[0]
        if self._scratch[0].shape[0] != n:
            self._scratch = _scratch(n)
        modes, targets, msg = self._scratch
        row = 0
        while True:
            row, actions = fastpath.policy_step(
                obs, uids, now, row, self._offsets, self._icfg, self._fcfg, self._bins,
                self.curve_info, self.preview_arc, self.capacities, state.ints, state.times, state.refused,
                state.outbox, state.passed, state.passed_t, state.off, state.off_t, state.res,
                modes, targets, msg)
            if row == -1:
                return actions
            if row >= 0:
                state.grow(capacity=2 * state.capacity)
                continue
            if uids.size == 0:
                uids = obs[:, self.layout["status"]][:, 1].round().astype(np.int64)
            if uids.min() < 0:
                raise ValueError(f"uids must be >= 0, got {uids.min()}")
            state.grow(size=int(uids.max()) + 1)
            row = 0

    def _protocol(self, uid: int) -> RobotProtocol:
        proto = self._protocols.get(uid)
        if proto is None:
            proto = RobotProtocol(self.preset, self.n_curves, self.claim_tolerance, self.dt,
                                  capacities=tuple(self.capacities.tolist()),
                                  comm_radius=self.comm_radius)
            self._protocols[uid] = proto
        return proto

    def _views(self, obs: NDArray, uids: NDArray) -> list[View]:
        """The protocol's view of each row of float64 observations (n, D)."""
        L = self.layout
        status = obs[:, L["status"]].tolist()
        distance = obs[:, L["curve_distance"].start].tolist()
        spacing = obs[:, L["spacing"].start].tolist()
        ring_gap = obs[:, L["ring_gap"]]
        ring_uid = np.rint(obs[:, L["ring_uid"]]).astype(np.int64)
        nbs, curves, inbox = L.neighbours(obs), L.curves(obs), L.inbox(obs)
        point, tangent = obs[:, L["curve_point"]], obs[:, L["curve_tangent"]]
        kappa = obs[:, L["curve_curvature"].start].tolist()
        return [
            View(uid=uid, admitted=s[0] > 0.5, assigned=round(s[3]), obs_target=round(s[2]),
                 distance=distance[r], spacing=spacing[r], ring_gap=ring_gap[r],
                 ring_uid=ring_uid[r], neighbours=nbs[r], curves=curves[r], inbox=inbox[r],
                 curve_point=point[r], tangent=tangent[r], curvature=kappa[r])
            for r, (uid, s) in enumerate(zip(uids.tolist(), status))
        ]

    def _act_per_robot(self, obs: NDArray, uids: NDArray, now: float) -> NDArray[np.float32]:
        """`act` with every robot through `RobotProtocol.step` and the numpy laws."""
        present = set(uids.tolist())
        for u in [u for u in self._protocols if u not in present]:
            del self._protocols[u]
        decisions = [self._protocol(v.uid).step(v, now) for v in self._views(obs, uids)]
        modes = np.array([d.mode for d in decisions])
        targets = np.array([d.target for d in decisions], dtype=np.int64)
        chasing = np.array([now - self._protocols[u].chase_at < law.CHASE_WINDOW
                            for u in uids.tolist()], dtype=bool)
        motion = self.motion(obs, modes, targets, uids, chasing)
        return self._encode(motion, decisions)

    def _encode(self, motion: NDArray, decisions: list) -> NDArray[np.float32]:
        """`ActionCodec.encode_many` of the motion and each decision's target and message."""
        msgs = [d.message for d in decisions]
        return self.codec.encode_many(
            motion, [d.target for d in decisions], [int(m.type) for m in msgs],
            [m.to for m in msgs], [m.uid_k for m in msgs], [m.uid_j for m in msgs],
            [m.b0 for m in msgs], [m.b1 for m in msgs])

    def motion(self, obs: NDArray, modes: NDArray, targets: NDArray,
               uids: NDArray | None = None, chasing: NDArray | None = None) -> NDArray:
        """Normalised motion commands (n, 2) for each row's mode (admission.TRACK, ...) of the
        robots `uids` (n,) (by default each observation's own); gap closing acts on the rows
        `chasing` (n,) marks (robots that learned within CHASE_WINDOW that their ring has two
        gaps out of reach, `RobotProtocol.chase_at`; None: none)."""
        p, L = self.preset, self.layout
        n = obs.shape[0]
        vel = obs[:, L["velocity"]]
        dist = obs[:, L["curve_distance"]][:, 0]
        cp = obs[:, L["curve_point"]]
        tan = obs[:, L["curve_tangent"]]
        kappa = obs[:, L["curve_curvature"]][:, 0]
        desired = obs[:, L["desired_speed"]][:, 0]
        u_d = obs[:, L["spacing"]][:, 0]
        ring_gap = obs[:, L["ring_gap"]]
        preview = L.preview(obs)
        nbs = L.neighbours(obs)
        curves = L.curves(obs)[:, : self.n_curves]
        obs_target = np.rint(obs[:, L["status"]][:, 2]).astype(np.int64)
        admitted = obs[:, L["status"]][:, 0] > 0.5

        h, travel, own = self.curve_info[np.clip(obs_target, 0, self.n_curves - 1)].T
        ds = law.lookahead_arc(p.omega, p.omega_unit, p.K, p.b, desired, self.nominal_speed, h)
        if p.law == "parametric":
            attract = law.parametric_attraction(p.K, cp, preview, self.preview_arc, ds)
        else:
            use_f = (own > 0.5) & (p.implicit_field == "f")
            f = np.where(use_f, obs[:, L["implicit_f"]][:, 0], dist)
            grad = np.where(use_f[:, None], obs[:, L["implicit_grad"]],
                            law.outward_normal(dist, cp, tan))
            attract = law.implicit_attraction(p.K, p.K * ds, f, grad, travel)
        # robots not admitted give way to admitted ones (a wider safety distance to them)
        yields = (~admitted)[:, None] & (nbs[..., 7] > 0.5)
        f_r = law.repulsion(p.K_r, p.d_s + p.yield_distance * yields, nbs)
        f_q = law.spacing_force(p.K_u, u_d, ring_gap, tan, admitted & (modes == TRACK))
        if p.chase_speed > 0.0 and chasing is not None and chasing.any():
            if uids is None:
                uids = np.rint(obs[:, L["status"]][:, 1]).astype(np.int64)
            level = np.array([law.chase_level(self.comm_radius, g)
                              for g in ring_gap[:, 0].tolist()], dtype=np.float64)
            ahead = np.rint(obs[:, L["ring_uid"]][:, 0]).astype(np.int64)
            reach = np.array([in_reach(g, a, nb, self.comm_radius) for g, a, nb
                              in zip(ring_gap[:, 0].tolist(), ahead.tolist(), nbs)], dtype=bool)
            speed = law.gap_closing(p.chase_speed, level, u_d, ring_gap[:, 0],
                                    (ahead >= 0) & (ahead != uids), reach,
                                    admitted & (modes == TRACK) & chasing)
            f_q = f_q + p.b * (speed[:, None] * tan)
        hold = law.standoff_attraction(p.K, dist, cp, tan, p.standoff)
        # before the env switches the observed curve: the curve slot's bearing and distance
        rows = np.arange(n)
        slot = curves[rows, np.clip(targets, 0, self.n_curves - 1)]
        other = (targets >= 0) & (targets != obs_target)
        hold = np.where(other[:, None], p.K * slot[:, 2:4] * (np.abs(slot[:, 1]) - p.standoff)[:, None],
                        hold)
        near = np.clip(p.clear_distance + 0.05 - np.abs(curves[..., 1]), 0.0, None)  # (n, C)
        away = -p.K * (curves[..., 2:4] * near[..., None]).sum(axis=1)

        goal = np.zeros((n, 2))
        goal = np.where((modes == TRACK)[:, None] | (modes == APPROACH)[:, None], attract, goal)
        goal = np.where((modes == HOLD)[:, None], hold, goal)
        goal = np.where((modes == SLIDE)[:, None], hold - (p.b * p.slide_speed) * tan, goal)
        goal = np.where((modes == CLEAR)[:, None], away, goal)
        if p.dynamics == "velocity":
            # the goal term saturates at the top speed, so f_r and f_q always dominate it
            V = law.saturate(law.to_velocity(goal, p.b), self.top_speed)
            V = V + law.to_velocity(f_q + f_r, p.b)
            accel = (V - vel) / self.dt
        else:
            accel = law.to_acceleration(goal + f_q + f_r, p.b, vel)
            V = vel + accel * self.dt
        if self.actuation == "holonomic":
            return law.holonomic_command(accel, self.robot)
        ff = p.turn_feedforward
        on_curve = (modes == TRACK) | (modes == APPROACH)
        kap = np.where(on_curve, kappa, 0.0) if ff else None
        return law.unicycle_command(V, p.lookahead, kap, tan if ff else None, self.robot)


def _with_protocol(preset: Preset, env_protocol: str) -> Preset:
    """`preset` with its protocol resolved against the env's (`Preset.protocol`)."""
    if preset.protocol is None:
        return replace(preset, protocol=preset.paper_variant if env_protocol == "paper"
                       else env_protocol)
    if BUS_RULES[preset.protocol] != env_protocol:
        raise ValueError(f"protocol {preset.protocol!r} of preset {preset.name!r} needs the env's "
                         f"protocol={BUS_RULES[preset.protocol]!r}, got {env_protocol!r}")
    return preset


def _scratch(n: int) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Per-step outputs of the protocol kernel for n robots: modes, targets, messages (n, 6)."""
    return (np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64),
            np.empty((n, 6), dtype=np.int64))
