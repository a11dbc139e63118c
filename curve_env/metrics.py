"""Episode metrics: record an episode step by step, then measure it (keys fixed by issue 4).

```python
recorder = EpisodeRecorder()
obs, infos = env.reset(seed=0)
recorder.record(env)
while env.agents:
    obs, rewards, terms, truncs, infos = env.step(policy(obs))
    recorder.record(env, rewards)
result = compute(recorder, env, settle=30.0)
```

Settled robot-steps
-------------------
Tracking quality is measured only on *settled* robot-steps: a robot at time t counts if it is
admitted to a curve at t, t >= `settle`, and it has been admitted for at least
`admitted_for` seconds (default `settle / 2`), so a robot that joins late is not judged while it
is still converging onto its curve.

Keys of `compute` (SI units)
----------------------------
| key | meaning |
|---|---|
| `curve_distance_mean`, `curve_distance_max` | mean / max \\|signed distance\\| to the assigned curve over settled robot-steps [m] |
| `spacing_min_ratio` | min ring gap (ahead or behind) / u_d over settled robot-steps with another admitted robot on the curve |
| `speed_mean` | mean along-curve speed over settled robot-steps [m/s] |
| `speed_cv` | its coefficient of variation, std / \\|mean\\| |
| `speed_error` | mean \\|v - v_desired\\| / v_desired over settled robot-steps (v_desired includes the speed profile) |
| `contacts` | robot-robot contacts over the whole episode: control steps x robot pairs in contact |
| `wall_contacts` | robot-wall contacts over the whole episode: control steps x (robot, wall) pairs |
| `min_separation` | minimum centre-to-centre distance between two robots over the whole episode [m] |
| `min_clearance` | `min_separation` - 2 x robot radius [m] (< 0 never happens with rigid contacts) |
| `admitted` | curve name -> robots admitted to it at the end |
| `refused` | robots alive at the end that are admitted nowhere |
| `refusals` | curve name -> admission attempts that curve refused |
| `messages_total` | messages sent during the episode |
| `referee_overrides` | grants and claims beyond a curve's N the env's referee turned into refusals (config `referee`) |
| `messages_per_admission_max` | most messages of one admission attempt that ended admitted or refused |
| `messages_per_admission_ratio_max` | the same attempt-wise, over 2n (n = robots on the curve at the request); <= 1 is the paper's bound |
| `admission_outcomes` | outcome -> attempts (admitted, refused, not_on_curve, busy, claimed, abandoned, left) among the last `curve_env.comms.MAX_CLOSED` |
| `return_mean` | mean over robots of the sum of their rewards (steps after reset) |
| `reward_terms` | term name -> mean over robots of the sum of that (unweighted) term |
| `robots`, `steps`, `seconds`, `settle` | robots seen, control steps, episode length [s], settling time [s] |
| `settled_robot_steps` | how many robot-steps the tracking metrics average over |
| `capacity`, `spacing` | curve name -> N and u_d [m] |

A quantity that is undefined (no settled robot-steps, no two robots, no closed admission) is
None, never NaN. Curves that share a name are keyed `name#index`.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

ROW_FIELDS = ("slots", "position", "target", "assigned", "distance", "along_speed",
              "desired_speed", "spacing", "ring_gap", "has_ring", "robot_contacts",
              "wall_contacts", "reward")
"""per-robot columns the recorder keeps (plus `step` and one column per reward term)"""


@dataclass(frozen=True)
class Rows:
    """The recorded episode as flat arrays: one row per (step, robot), steps in order."""

    step: NDArray[np.int64]  # (R,) index into `time`
    slots: NDArray[np.int64]  # (R,) robot uid (slot)
    position: NDArray  # (R, 2) [m]
    target: NDArray[np.int64]  # (R,) target curve index
    assigned: NDArray[np.int64]  # (R,) assigned curve index, -1 when not admitted
    distance: NDArray  # (R,) signed distance to the target curve [m]
    along_speed: NDArray  # (R,) [m/s]
    desired_speed: NDArray  # (R,) [m/s]
    spacing: NDArray  # (R,) u_d of the target curve [m]
    ring_gap: NDArray  # (R, 2) gaps ahead / behind along the target curve [m]
    has_ring: NDArray[np.bool_]  # (R,) another admitted robot on the target curve
    robot_contacts: NDArray[np.int64]  # (R,) robots touched during the step
    wall_contacts: NDArray[np.int64]  # (R,) walls touched during the step
    reward: NDArray  # (R,)
    terms: dict[str, NDArray]  # name -> (R,) unweighted reward term
    time: NDArray  # (T,) [s] of each step
    min_distance: NDArray  # (T,) closest pair of robot centres [m], inf with fewer than 2


class EpisodeRecorder:
    """Keeps compact per-step arrays of one episode, read from `env.record`.

    Call `record(env)` after `reset` and `record(env, rewards)` after every `step`. A second
    call at the same time (e.g. after `add_robots`) replaces that step's record; a time earlier
    than the last one raises ValueError (use a new recorder per episode).
    """

    def __init__(self) -> None:
        self._time: list[float] = []
        self._min_distance: list[float] = []
        self._cols: list[dict[str, NDArray]] = []
        self._terms: list[dict[str, NDArray]] = []
        self._rows: Rows | None = None

    def __len__(self) -> int:
        return len(self._time)

    def record(self, env, rewards: dict[str, float] | None = None) -> None:
        """Store the step in `env.record`; `rewards` (agent -> reward), when given, replaces the
        recorded reward of those agents (so a wrapper's reshaped reward is what is measured)."""
        rec = env.record
        if rec is None:
            raise ValueError("env.record is empty: call env.reset() before recording")
        t = float(rec.time)
        if self._time and t < self._time[-1] - 1e-12:
            raise ValueError(
                f"step at t={t} s is earlier than the last recorded one (t={self._time[-1]} s); "
                "use a new EpisodeRecorder for each episode"
            )
        if self._time and abs(t - self._time[-1]) <= 1e-12:
            self._time.pop()
            self._min_distance.pop()
            self._cols.pop()
            self._terms.pop()
        reward = np.asarray(rec.reward, dtype=np.float64).copy()
        if rewards:
            for r, s in enumerate(rec.slots):
                name = env.possible_agents[int(s)]
                if name in rewards:
                    reward[r] = float(rewards[name])
        cols = {
            "slots": rec.slots, "position": rec.position, "target": rec.target,
            "assigned": rec.assigned, "distance": rec.distance, "along_speed": rec.along_speed,
            "desired_speed": rec.desired_speed, "spacing": np.asarray(env.spacings)[rec.target],
            "ring_gap": rec.ring_gap, "has_ring": rec.has_ring,
            "robot_contacts": rec.robot_contacts, "wall_contacts": rec.wall_contacts,
            "reward": reward,
        }
        self._cols.append({k: np.array(v, copy=True) for k, v in cols.items()})
        self._terms.append({k: np.array(v, dtype=np.float64) for k, v in rec.terms.items()})
        self._time.append(t)
        self._min_distance.append(min_centre_distance(rec.position))
        self._rows = None

    def rows(self) -> Rows:
        """The episode so far as flat arrays (cached until the next `record`)."""
        if not self._time:
            raise ValueError("nothing recorded: call record(env) after reset and every step")
        if self._rows is None:
            counts = [c["slots"].shape[0] for c in self._cols]
            cols = {k: np.concatenate([c[k] for c in self._cols]) for k in ROW_FIELDS}
            cols["position"] = cols["position"].reshape(-1, 2)
            cols["ring_gap"] = cols["ring_gap"].reshape(-1, 2)
            names = sorted({k for t in self._terms for k in t})
            terms = {k: np.concatenate([t.get(k, np.zeros(n)) for t, n in zip(self._terms, counts)])
                     for k in names}
            self._rows = Rows(
                step=np.repeat(np.arange(len(counts), dtype=np.int64), counts), terms=terms,
                time=np.asarray(self._time), min_distance=np.asarray(self._min_distance), **cols,
            )
        return self._rows


def min_centre_distance(positions: NDArray) -> float:
    """Smallest distance between two of `positions` (n, 2) [m]; inf if n < 2 (KD-tree)."""
    if positions.shape[0] < 2:
        return math.inf
    d, _ = cKDTree(positions).query(positions, k=2)
    return float(d[:, 1].min())


def settled_mask(rows: Rows, settle: float, admitted_for: float | None = None) -> NDArray[np.bool_]:
    """(R,) rows of admitted robots at t >= settle that have been admitted >= admitted_for [s]."""
    if admitted_for is None:
        admitted_for = 0.5 * settle
    t = rows.time[rows.step]
    adm = rows.assigned >= 0
    since = np.full(int(rows.slots.max(initial=-1)) + 1, np.inf)
    np.minimum.at(since, rows.slots[adm], t[adm])  # first time each robot is seen admitted
    return adm & (t >= settle - 1e-9) & (t - since[rows.slots] >= admitted_for - 1e-9)


def compute(recorder: EpisodeRecorder, env, settle: float,
            admitted_for: float | None = None) -> dict:
    """The episode's metrics (see the module docstring for every key); `settle` [s]."""
    if not (isinstance(settle, (int, float)) and math.isfinite(settle) and settle >= 0):
        raise ValueError(f"settle must be a finite time >= 0 s, got {settle!r}")
    if admitted_for is not None and not (math.isfinite(admitted_for) and admitted_for >= 0):
        raise ValueError(f"admitted_for must be a finite time >= 0 s, got {admitted_for!r}")
    rows = recorder.rows()
    names = curve_keys(env)
    ok = settled_mask(rows, settle, admitted_for)
    absd = np.abs(rows.distance[ok])
    ring = ok & rows.has_ring
    gap_ratio = rows.ring_gap[ring].min(axis=1) / rows.spacing[ring]
    v, vd = rows.along_speed[ok], rows.desired_speed[ok]
    v_mean = float(v.mean()) if v.size else None
    last = rows.step == rows.step[-1]
    end_assigned = rows.assigned[last]
    counts = np.bincount(end_assigned[end_assigned >= 0], minlength=len(names))
    attempts = env.admission_attempts
    closed = [a for a in attempts if a.outcome in ("admitted", "refused")]
    bounded = [a for a in closed if a.n_on_curve > 0]
    rewarded = rows.time[rows.step] > 0.0  # the observation at reset carries no reward
    robots = np.unique(rows.slots)
    n_robots = max(robots.size, 1)
    min_sep = float(rows.min_distance.min())
    radius = float(env.cfg.robot.radius)
    return _finite({
        "curve_distance_mean": float(absd.mean()) if absd.size else None,
        "curve_distance_max": float(absd.max()) if absd.size else None,
        "spacing_min_ratio": float(gap_ratio.min()) if gap_ratio.size else None,
        "speed_mean": v_mean,
        "speed_cv": float(v.std() / abs(v_mean)) if v_mean else None,
        "speed_error": float(np.mean(np.abs(v - vd) / vd)) if v.size else None,
        "contacts": math.ceil(int(rows.robot_contacts.sum()) / 2),
        "wall_contacts": int(rows.wall_contacts.sum()),
        "min_separation": min_sep if math.isfinite(min_sep) else None,
        "min_clearance": min_sep - 2 * radius if math.isfinite(min_sep) else None,
        "admitted": {n: int(c) for n, c in zip(names, counts)},
        "refused": int(np.sum(end_assigned < 0)),
        "refusals": {n: sum(1 for a in attempts if a.outcome == "refused" and a.curve == i)
                     for i, n in enumerate(names)},
        "messages_total": int(env.message_counters.sent),
        "referee_overrides": int(env.message_counters.referee_overrides),
        "messages_per_admission_max": max((int(a.messages) for a in closed), default=None),
        "messages_per_admission_ratio_max": max(
            (a.messages / (2.0 * a.n_on_curve) for a in bounded), default=None),
        "admission_outcomes": dict(sorted(Counter(a.outcome for a in attempts).items())),
        "return_mean": float(rows.reward[rewarded].sum() / n_robots),
        "reward_terms": {k: float(t[rewarded].sum() / n_robots) for k, t in rows.terms.items()},
        "robots": int(robots.size),
        "steps": int(rows.time.size - 1 if rows.time[0] == 0.0 else rows.time.size),
        "seconds": float(rows.time[-1]),
        "settle": float(settle),
        "settled_robot_steps": int(ok.sum()),
        "capacity": {n: int(c) for n, c in zip(names, env.capacities)},
        "spacing": {n: float(s) for n, s in zip(names, env.spacings)},
    })


def curve_keys(env) -> list[str]:
    """Each curve's key in the metrics: its name, or `name#index` when names repeat."""
    names = [c.name for c in env.curves]
    repeated = {n for n, k in Counter(names).items() if k > 1}
    return [f"{n}#{i}" if n in repeated else n for i, n in enumerate(names)]


def _finite(d: dict) -> dict:
    """`d` with every non-finite float replaced by None (recursively)."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out[k] = _finite(v)
        elif isinstance(v, float) and not math.isfinite(v):
            out[k] = None
        else:
            out[k] = v
    return out
