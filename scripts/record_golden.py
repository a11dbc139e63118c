"""Record the golden episodes: `python scripts/record_golden.py` writes tests/data/golden/.

A golden episode is a short seeded run of `curve_env.env.CurveTrackingEnv` stored step by step
(the reset as step 0), so that `tests/test_golden.py` can replay it and demand bitwise equality.
Re-record only for an intended change of behaviour, and name that change in the commit.

Scenarios
---------
| name | driver | what it covers |
|---|---|---|
| `circle_admission` | reference policy | robots start off one circle and are admitted (requests, replies, claims) |
| `join_leave` | reference policy | a schedule of joins, random and named removals |
| `two_curves_refused` | reference policy | two small curves, more robots than the first one holds: refusals |
| `holonomic` | reference policy (paper preset) | holonomic point masses, the paper's acceleration law |
| `random_contacts` | seeded random actions | robot-robot and wall contacts, random messages, lossy and delayed radio |

Every field of `EnvConfig`, `RobotParams`, `RewardWeights` and `baselines.Preset` is written out
in each scenario (`check_pinned` refuses a scenario that leaves one to its default), so a change
of a default does not move the goldens.

Stored per step (each field concatenated over the steps, with `<field>.offsets` (T + 2,) giving
step t's rows `offsets[t]:offsets[t + 1]`; rows of one step in the order given)
--------------------------------------------------------------------------------------------------
| field | rows of step t | dtype |
|---|---|---|
| `agents` | slots of `env.agents` after the step | int64 |
| `obs_slots` | slots of the observation dict's keys, in its order | int64 |
| `obs` | the observations (D,) in that order | the env's (float32) |
| `info` | per observation row: its `INFO_KEYS` values (infos="full") | float64 |
| `reward`, `terminated`, `truncated` | per observation row (none at step 0, the reset) | float64, bool |
| `slots` | robots of the step's physics state (`env.record`: the pymunk bodies after the substeps) | int64 |
| `position`, `heading`, `velocity` | per `slots` row [m], [rad], [m/s] | float64 |
| `counters` | one row: the numbers of `env.message_counters` (`COUNTER_KEYS` order), episode totals | int64 |

Files: `<scenario>.npz` (zip entries with a fixed timestamp, so equal data gives equal bytes) and
`golden.json` (the scenarios, the field and key names, the versions and commit recorded at).
"""

from __future__ import annotations

import dataclasses
import io
import json
import platform
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Any

import numba
import numpy as np
import pymunk
from numpy.typing import NDArray

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # run as `python scripts/record_golden.py` from a checkout
    sys.path.insert(0, str(ROOT))

from baselines import ReferencePolicy
from baselines.presets import Preset
from curve_env.comms import Counters
from curve_env.config import EnvConfig, RewardWeights
from curve_env.env import INFO_KEYS, CurveTrackingEnv
from curve_env.physics import compiled_path_status
from curve_env.robot import RobotParams

OUT_DIR = ROOT / "tests" / "data" / "golden"
SIDECAR = "golden.json"
ZIP_TIME = (1980, 1, 1, 0, 0, 0)
"""timestamp of every zip entry (the zip format's earliest), so files depend on data only"""

ROBOT = {"radius": 0.035, "mass": 0.15, "wheel_radius": 0.0205, "axle_length": 0.053,
         "max_wheel_speed": 6.28, "max_accel": 2.0, "holonomic_max_speed": 0.5}
"""e-puck body and limits: [m], [kg], [m], [m], [rad/s], [m/s^2], [m/s]"""
REWARD = {"distance": 1.0, "approach": 0.2, "spacing": 1.0, "speed": 0.5, "collision": 1.0,
          "message": 0.01}
BASE = {
    "render_mode": None, "infos": "full", "dead_actions": "ignore", "arena": [2.0, 1.5],
    "control_dt": 0.05, "substeps": 16, "robot": ROBOT, "spacing": 0.25, "desired_speed": 0.08,
    "comm_radius": 0.5, "sensing_radius": 0.5, "n_neighbours": 6,
    "preview_distances": [0.02, 0.05, 0.1, 0.2], "n_inbox": 4, "obs_mode": "raw",
    "max_curves": 4, "curve_resolution": 256, "claim_tolerance": 0.05, "protocol": "paper",
    "referee": True, "message_loss": 0.0, "message_delay": 0, "reward": REWARD, "task": None, "physics": "pymunk",
    "actuation": "unicycle", "schedule": [],
}
"""the env settings every scenario shares unless it says otherwise: 20 Hz control [s] with 16
physics substeps, arena [m], speeds [m/s], radii and distances [m]"""
CIRCLE = {"type": "circle", "name": "circle", "center": [1.0, 0.75], "radius": 0.5}
"""the built-in circle's geometry [m], written out"""
SMALL_CIRCLES = [
    {"type": "circle", "name": "left", "center": [0.55, 0.75], "radius": 0.2, "spacing": 0.4},
    {"type": "circle", "name": "right", "center": [1.5, 0.75], "radius": 0.2, "spacing": 0.4},
]
"""two disjoint circles [m], each with capacity N = 3 (2 pi 0.2 m / 0.4 m)"""
EPUCK = {
    "name": "epuck", "law": "parametric", "implicit_field": "signed_distance",
    "dynamics": "velocity", "K": 90.0, "K_u": 90.0, "K_r": 300.0, "b": 15.0, "omega": 1.0,
    "omega_unit": "speed", "d_s": 0.11, "yield_distance": 0.06, "lookahead": 0.015,
    "turn_feedforward": True, "standoff": 0.15, "request_range": 0.35, "protocol": "short",
    "paper_variant": "short", "slide_speed": 0.04, "chase_speed": 0.0, "hop_timeout": 0.05,
    "repeats": 1, "gap_margin": 0.03, "reply_timeout": 4.0, "reserve_timeout": 20.0,
    "claim_retry": 1.0, "clear_distance": 0.2, "retry_after": 20.0,
}
"""`baselines.EPUCK` with the protocol it runs on the env's protocol='paper' ('short'); gains
[1/s^2], damping [1/s], distances [m], times [s]"""
PAPER = {**EPUCK, "name": "paper", "implicit_field": "f", "dynamics": "acceleration",
         "K": 100.0, "K_u": 500.0, "K_r": 500.0, "omega": 5.0, "omega_unit": "points",
         "d_s": 0.1, "protocol": "paper", "paper_variant": "paper"}
"""`baselines.PAPER` with the protocol it runs on the env's protocol='paper' (Algorithms 1
and 2 as printed)"""


def _scenario(seed: int, preset: dict | None, steps: int, **config: Any) -> dict[str, Any]:
    return {"seed": seed, "preset": preset, "action_seed": None if preset else seed,
            "config": {**BASE, "max_cycles": steps, **config}}


SCENARIOS: dict[str, dict[str, Any]] = {
    "circle_admission": _scenario(0, EPUCK, 200, curves=[CIRCLE], n_robots=5, max_robots=5),
    "join_leave": _scenario(
        2, EPUCK, 300, curves=[CIRCLE], n_robots=4, max_robots=7,
        schedule=[{"t": 3.0, "add": 2}, {"t": 6.0, "remove": 2},
                  {"t": 9.0, "add": 1, "remove": ["robot_0"]}, {"t": 12.0, "remove": ["robot_4"]}]),
    "two_curves_refused": _scenario(1, EPUCK, 200, curves=SMALL_CIRCLES, n_robots=8,
                                    max_robots=8),
    "holonomic": _scenario(
        3, PAPER, 200, curves=[CIRCLE], n_robots=4, max_robots=4, actuation="holonomic",
        control_dt=0.005, substeps=4, desired_speed=0.26179666141476443,
        robot={**ROBOT, "max_wheel_speed": 19.155853274251054, "max_accel": 20.0}),
    "random_contacts": _scenario(
        4, None, 150, curves=[{**CIRCLE, "center": [0.5, 0.4], "radius": 0.3}], n_robots=8,
        max_robots=8, arena=[1.0, 0.8], message_loss=0.2, message_delay=2),
}
"""name -> seed of reset, preset of the reference policy (None: seeded random actions from
action_seed) and the complete env config"""

COUNTER_KEYS = tuple(
    f.name if f.default_factory is dataclasses.MISSING else f"{f.name}.{k}"
    for f in dataclasses.fields(Counters)
    for k in ([None] if f.default_factory is dataclasses.MISSING else f.default_factory())
)
"""the numbers of `Counters`: its int fields, then each count of its dict fields"""
FIELDS = ("agents", "slots", "position", "heading", "velocity", "obs_slots", "obs", "info",
          "reward", "terminated", "truncated", "counters")
"""what each step stores (the module docstring's table), the physics state before what is
computed from it"""


def check_pinned(name: str, scenario: dict[str, Any]) -> None:
    """Raise ValueError if `scenario` leaves a field of EnvConfig, RobotParams, RewardWeights
    or Preset to its default."""
    cfg, preset = scenario["config"], scenario["preset"]
    wanted = [("config", EnvConfig, cfg), ("config.robot", RobotParams, cfg.get("robot", {})),
              ("config.reward", RewardWeights, cfg.get("reward", {}))]
    if preset is not None:
        wanted.append(("preset", Preset, preset))
    for where, cls, given in wanted:
        names = set(RewardWeights()) if cls is RewardWeights else {f.name for f in dataclasses.fields(cls)}
        missing = sorted(names - set(given))
        if missing:
            raise ValueError(f"scenario {name!r}: {where} leaves {missing} to their defaults; "
                             "write every key out")


def counters(env: CurveTrackingEnv) -> NDArray[np.int64]:
    """`env.message_counters` as one row (`COUNTER_KEYS` order)."""
    c = env.message_counters
    out = []
    for key in COUNTER_KEYS:
        top, _, sub = key.partition(".")
        out.append(getattr(c, top)[sub] if sub else getattr(c, top))
    return np.asarray(out, dtype=np.int64)


def step_rows(env: CurveTrackingEnv, obs: dict, infos: dict,
              result: tuple | None) -> dict[str, NDArray]:
    """What one step stores; `result` = (rewards, terminations, truncations) of `step`, None
    for the reset."""
    slot_of = {a: i for i, a in enumerate(env.possible_agents)}
    names = list(obs)
    dtype = env.observation_space(env.possible_agents[0]).dtype
    rec = env.record
    rows = {
        "agents": np.asarray([slot_of[a] for a in env.agents], dtype=np.int64),
        "obs_slots": np.asarray([slot_of[a] for a in names], dtype=np.int64),
        "obs": np.asarray([obs[a] for a in names], dtype=dtype).reshape(len(names), -1),
        "slots": np.asarray(rec.slots, dtype=np.int64).copy(),
        "position": np.asarray(rec.position, dtype=np.float64).copy(),
        "heading": np.asarray(rec.heading, dtype=np.float64).copy(),
        "velocity": np.asarray(rec.velocity, dtype=np.float64).copy(),
        "counters": counters(env)[None, :],
    }
    acted = [] if result is None else names
    rew, term, trunc = result or ({}, {}, {})
    rows["reward"] = np.asarray([rew[a] for a in acted], dtype=np.float64)
    rows["terminated"] = np.asarray([term[a] for a in acted], dtype=bool)
    rows["truncated"] = np.asarray([trunc[a] for a in acted], dtype=bool)
    info = [[infos[a][k] for k in INFO_KEYS] for a in names]
    rows["info"] = np.asarray(info, dtype=np.float64).reshape(len(names), len(INFO_KEYS))
    for a in names:
        if set(infos[a]) != set(INFO_KEYS):
            raise ValueError(f"info of {a} has keys {sorted(infos[a])}, expected INFO_KEYS")
    return rows


def run_episode(scenario: dict[str, Any]) -> list[dict[str, NDArray]]:
    """Run one scenario to its end: the stored rows of the reset and of every step."""
    env = CurveTrackingEnv(**scenario["config"])
    try:
        obs, infos = env.reset(seed=scenario["seed"])
        steps = [step_rows(env, obs, infos, None)]
        if scenario["preset"] is not None:
            policy = ReferencePolicy(env, Preset(**scenario["preset"]), fast=True)
            policy.reset()
            act = policy
        else:
            rng = np.random.default_rng(scenario["action_seed"])
            dim = env.action_space(env.possible_agents[0]).shape[0]

            def act(_obs: dict) -> dict:
                return {a: rng.uniform(-1.0, 1.0, dim).astype(np.float32) for a in env.agents}
        while env.agents:
            obs, rew, term, trunc, infos = env.step(act(obs))
            steps.append(step_rows(env, obs, infos, (rew, term, trunc)))
    finally:
        env.close()
    return steps


def pack(steps: list[dict[str, NDArray]]) -> dict[str, NDArray]:
    """Per-step rows -> one array per field plus its `<field>.offsets`."""
    out = {}
    for f in FIELDS:
        parts = [s[f] for s in steps]
        out[f] = np.concatenate(parts, axis=0)
        out[f"{f}.offsets"] = np.cumsum([0] + [len(p) for p in parts], dtype=np.int64)
    return out


def unpack(arrays: dict[str, NDArray]) -> list[dict[str, NDArray]]:
    """`pack`'s inverse: the rows of each step."""
    n = len(arrays[f"{FIELDS[0]}.offsets"]) - 1
    steps: list[dict[str, NDArray]] = [{} for _ in range(n)]
    for f in FIELDS:
        off = arrays[f"{f}.offsets"]
        for t in range(n):
            steps[t][f] = arrays[f][off[t]:off[t + 1]]
    return steps


def write_npz(path: Path, arrays: dict[str, NDArray]) -> None:
    """`np.savez_compressed` with fixed entry timestamps: the bytes depend on the data only."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=9) as zf:
        for name in sorted(arrays):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arrays[name]),
                                      allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, buf.getvalue())


def load_npz(path: Path) -> dict[str, NDArray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


CODE_DIRS = ("curve_env", "baselines")
"""the code a golden records (the env and the reference policy)"""


def versions() -> dict[str, Any]:
    """The versions the goldens are recorded with, and the code's commit: the last one that
    changed `CODE_DIRS` (so re-recording at a commit that changed other files only gives the
    same bytes), and whether they hold uncommitted changes."""
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()

    return {
        "python": platform.python_version(), "machine": platform.machine(),
        "numpy": np.__version__, "pymunk": pymunk.version, "numba": numba.__version__,
        "physics_compiled_path": compiled_path_status()[0],
        "curve_env_commit": git("log", "-1", "--format=%H", "--", *CODE_DIRS),
        "curve_env_dirty": bool(git("status", "--porcelain", "--", *CODE_DIRS)),
    }


def jsonable(scenario: dict[str, Any]) -> dict[str, Any]:
    """The scenario as JSON gives it back (tuples as lists)."""
    return json.loads(json.dumps(scenario))


def main() -> None:
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    meta: dict[str, Any] = {"fields": list(FIELDS), "counter_keys": list(COUNTER_KEYS),
                            "info_keys": list(INFO_KEYS), "versions": versions(), "scenarios": {}}
    for name, scenario in SCENARIOS.items():
        check_pinned(name, scenario)
        steps = run_episode(scenario)
        path = OUT_DIR / f"{name}.npz"
        write_npz(path, pack(steps))
        meta["scenarios"][name] = {**jsonable(scenario), "steps": len(steps) - 1}
        print(f"{name}: {len(steps) - 1} steps, {path.stat().st_size / 1e3:.1f} kB, final "
              f"counters {dict(zip(COUNTER_KEYS, steps[-1]['counters'][0].tolist()))}")
    (OUT_DIR / SIDECAR).write_text(json.dumps(meta, indent=1) + "\n")


if __name__ == "__main__":
    main()
