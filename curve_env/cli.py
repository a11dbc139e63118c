"""`curve-env` (also `python -m curve_env`): run the reference controller, list the curves.

```
curve-env run                                   # reference policy, 6 robots on the circle, 60 s
curve-env run --curve peanut --curve circle --robots 20 --seconds 120 --json out.json
curve-env run --schedule '[{"t": 20, "add": 2}, {"t": 40, "remove": 1}]' --plot run.png
curve-env run --set comm_radius=1.0 --set reward.distance=2 --config env.yaml
curve-env curves                                # built-in curves: kind, length, u_d, capacity
```

`run` prints the metrics of `curve_env.metrics.compute` as a table (`--json PATH` writes them).
Its env config comes from, later winning: `curve_env.config.EnvConfig` defaults, `--config FILE`
(a YAML or JSON mapping of EnvConfig keys), the flags (`--curve`, `--robots`, ...), then each
`--set KEY=VALUE` (VALUE parsed as JSON when it parses, else taken as a string; `robot.NAME` and
`reward.NAME` set one field of those sections).

Everything is checked before the episode starts: arguments, the env config, curve and schedule
files, and the output paths (so metrics are never lost to an unwritable `--json`). Bad input
ends with a one-line `error: ...` and exit status 2 (argparse's usage errors also exit 2); a
missing optional dependency with exit status 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import math
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from curve_env import files, rewards
from curve_env.config import ACTUATIONS, EnvConfig
from curve_env.rewards import RewardWeights

PRESETS = ("epuck", "paper")
POLICIES = ("reference", "zero")
UNITS = {
    "curve_distance_mean": "m", "curve_distance_max": "m", "spacing_min_ratio": "x u_d",
    "speed_mean": "m/s", "speed_error": "x v_d", "contacts": "robot pairs x steps",
    "wall_contacts": "robot-wall pairs x steps", "min_separation": "m", "min_clearance": "m",
    "admitted": "robots", "refused": "robots", "refusals": "attempts",
    "messages_total": "messages", "messages_per_admission_max": "messages",
    "messages_per_admission_ratio_max": "x 2n", "admission_outcomes": "attempts",
    "robots": "robots", "steps": "steps", "seconds": "s", "settle": "s",
    "settled_robot_steps": "robot-steps", "capacity": "robots", "spacing": "m",
}
MAX_STEPS = 100_000
"""control steps per run (5000 s at 20 Hz): the recorder keeps about 4-13 kB per step (6 to 60
robots), so this bounds it near 1 GB"""
MAX_ROBOTS = 10_000
"""upper bound of --robots (the default 2 x 1.5 m arena fits about 160 e-pucks)"""
MAX_SEED = 2**64
"""seeds are in [0, MAX_SEED)"""
MAX_FILE_BYTES = 1_000_000
"""largest --config / --schedule file read [bytes]"""
DERIVED = {"max_cycles": "--seconds", "render_mode": "--render or --video"}
"""env config keys the run sets from its own flags"""
NESTED = {f.name: type(f.default_factory()) for f in dataclasses.fields(EnvConfig)
          if f.default_factory is not dataclasses.MISSING
          and (dataclasses.is_dataclass(f.default_factory())
               or isinstance(f.default_factory(), RewardWeights))}
"""EnvConfig keys holding a dataclass or the reward weights, settable field by field
(`robot.radius`, `reward.distance`)"""


def _field_names(cls: type) -> set[str]:
    """The fields of a NESTED section: a dataclass's, or the registered reward terms."""
    return set(rewards.registered()) if cls is RewardWeights else {f.name for f in dataclasses.fields(cls)}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `curve-env` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, OverflowError) as err:  # OverflowError: a number too large for its use
        print(f"error: {err}", file=sys.stderr)
        return 2
    except ImportError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    except OSError as err:  # e.g. the disk filled while writing an output
        print(f"error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with the `run` and `curves` subcommands."""
    parser = argparse.ArgumentParser(
        prog="curve-env", description="Multi-robot closed-curve tracking (curve_env).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="{run,curves}")

    run_p = sub.add_parser(
        "run", help="run a policy (the paper's controller by default) and print its metrics",
        description="Run an episode and print its metrics (see curve_env.metrics). The env "
                    "config: EnvConfig defaults < --config FILE < the flags < --set.")
    run_p.add_argument("--curve", action="append", metavar="NAME_OR_FILE",
                       help="a built-in curve name or a curve file (.json, .csv, .svg); repeat "
                            "for several curves, in preference order (default: circle)")
    run_p.add_argument("--robots", type=_bounded_int(1, MAX_ROBOTS), default=None,
                       help="robots at the start (default 6)")
    run_p.add_argument("--seconds", type=_positive, default=60.0,
                       help=f"episode length [s] (default 60; at most {MAX_STEPS} control steps)")
    run_p.add_argument("--seed", type=_bounded_int(0, MAX_SEED - 1), default=0,
                       help="random seed of reset, in [0, 2**64) (default 0)")
    run_p.add_argument("--settle", type=_non_negative, default=None,
                       help="settling time [s] before tracking is measured (default: half of "
                            "--seconds); a robot also counts only once admitted for settle/2")
    run_p.add_argument("--preset", choices=PRESETS, default="epuck",
                       help="controller preset (default epuck; 'paper' = the paper's gains for "
                            "point masses)")
    run_p.add_argument("--actuation", choices=ACTUATIONS, default=None,
                       help="robot actuation (default: holonomic with --preset paper, else "
                            "unicycle)")
    run_p.add_argument("--policy", choices=POLICIES, default="reference",
                       help="'reference' (baselines.ReferencePolicy, default) or 'zero' "
                            "(robots stand still; a baseline for the metrics)")
    run_p.add_argument("--schedule", metavar="JSON_OR_FILE",
                       help='joins and leaves: a JSON list such as \'[{"t": 20, "add": 2}, '
                            '{"t": 40, "remove": 1}]\' or a file holding one')
    run_p.add_argument("--spacing", type=_positive, default=None,
                       help="desired spacing u_d [m] for curves whose spec gives none")
    run_p.add_argument("--speed", type=_positive, default=None,
                       help="desired along-curve speed v_d [m/s]")
    run_p.add_argument("--config", type=Path, metavar="FILE",
                       help="env config keys (curve_env.config.EnvConfig) as a YAML or JSON "
                            "mapping, e.g. {comm_radius: 1.0, reward: {distance: 2.0}}")
    run_p.add_argument("--set", action="append", type=_assignment, default=[],
                       metavar="KEY=VALUE", dest="assignments",
                       help="set any EnvConfig key (repeatable; applied last); VALUE is JSON if "
                            "it parses, else a string; robot.NAME / reward.NAME set one field, "
                            "e.g. --set comm_radius=1.0 --set robot.max_wheel_speed=4")
    run_p.add_argument("--json", type=Path, metavar="PATH", help="write the metrics as JSON")
    run_p.add_argument("--plot", type=Path, metavar="PATH",
                       help="write a PNG: trajectories, distance, spacing and speed over time")
    run_p.add_argument("--video", type=Path, metavar="PATH", help="write a video (.mp4 or .gif)")
    run_p.add_argument("--render", action="store_true", help="show the episode in a window")
    run_p.add_argument("--quiet", action="store_true", help="no progress bar")
    run_p.set_defaults(func=run)

    curves_p = sub.add_parser("curves", help="list the built-in curves",
                              description="List the built-in curves with their length, "
                                          "default spacing u_d and capacity N = L / u_d.")
    curves_p.set_defaults(func=list_curves)
    return parser


def run(args: argparse.Namespace) -> int:
    """`curve-env run`: check everything, simulate, print the metrics table, write the files."""
    from curve_env.metrics import EpisodeRecorder, compute

    _check_outputs(args)
    env, steps, settle = _prepare(args)
    try:
        policy = _policy(args.policy, env, args.preset)
        recorder = EpisodeRecorder()
        episode = _episode(env, policy, recorder, args.seed, steps, quiet=args.quiet)
        if args.video:
            from curve_env.video import write_video

            write_video((env.render() for _ in episode), args.video,
                        fps=round(1.0 / env.cfg.control_dt))
        else:
            for _ in episode:
                pass
        metrics = compute(recorder, env, settle=settle)
        title = (f"{', '.join(c.name for c in env.curves)}: {env.cfg.n_robots} robots, "
                 f"{args.seconds:g} s, seed {args.seed}, {args.policy} policy "
                 f"({args.preset}), {env.cfg.actuation}")
        print(title)
        print(format_table(metrics))
        if args.json:
            args.json.write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n",
                                 encoding="utf-8")
        if args.plot:
            from curve_env.plot import plot_episode

            plot_episode(recorder, env, args.plot, settle=settle, title=title)
    finally:
        env.close()
    return 0


def _prepare(args: argparse.Namespace):
    """(env, control steps, settle [s]) from the arguments; raises ValueError before any step."""
    from curve_env.env import CurveTrackingEnv

    settle = 0.5 * args.seconds if args.settle is None else args.settle
    if settle > args.seconds:
        raise ValueError(f"--settle {settle:g} s is longer than the episode "
                         f"(--seconds {args.seconds:g})")
    config = env_config(args)
    try:
        cfg = EnvConfig.from_kwargs(**config)
        if not args.seconds / cfg.control_dt <= MAX_STEPS:
            raise ValueError(f"--seconds {args.seconds:g} is more than the {MAX_STEPS} control "
                             f"steps of {cfg.control_dt:g} s a run may have")
        steps = max(1, math.ceil(args.seconds / cfg.control_dt - 1e-9))
        if cfg.n_robots < 1:
            raise ValueError(f"n_robots must be >= 1 for a run (an episode ends as soon as no "
                             f"robot is left), got {cfg.n_robots}")
        env = CurveTrackingEnv(**config, max_cycles=steps)
    except (TypeError, OverflowError) as err:  # a value of the wrong type or size in the config
        raise ValueError(f"invalid env config: {err}") from None
    return env, steps, settle


def env_config(args: argparse.Namespace) -> dict[str, Any]:
    """The env kwargs of a run: --config FILE < flags < --set, then the preset's defaults."""
    config: dict[str, Any] = {}
    if args.config is not None:
        for key, value in read_mapping(args.config, f"--config {str(args.config)!r}").items():
            _assign(config, str(key), value, f"--config {str(args.config)!r}")
    flags = {"curves": args.curve, "n_robots": args.robots, "actuation": args.actuation,
             "schedule": None if args.schedule is None else _schedule(args.schedule),
             "spacing": args.spacing, "desired_speed": args.speed}
    config.update({k: v for k, v in flags.items() if v is not None})
    for key, value in args.assignments:
        _assign(config, key, value, "--set")
    curves = config.get("curves", ())
    for curve in curves if isinstance(curves, (list, tuple)) else [curves]:
        if isinstance(curve, str):
            _check_curve(curve)
    config.setdefault("actuation", "holonomic" if args.preset == "paper" else "unicycle")
    if args.render:
        config["render_mode"] = "human"
    elif args.video:
        config["render_mode"] = "rgb_array"
    if args.preset == "paper":
        from baselines.presets import paper_env_config

        # the paper's rate, resolution and speed; the user's robot fields go over its robot
        robot = config.pop("robot", {})
        try:
            config = paper_env_config(**config)
        except (TypeError, OverflowError) as err:
            raise ValueError(f"invalid env config: {err}") from None
        config["robot"] = {**config.get("robot", {}), **robot}
    return config


def _assign(config: dict[str, Any], key: str, value: Any, source: str) -> None:
    """config[key] = value for an EnvConfig key, or one field of a nested section."""
    names = {f.name for f in dataclasses.fields(EnvConfig)}
    section, dot, field = key.partition(".")
    if section not in names:
        raise ValueError(f"{source}: unknown env config key {section!r}; "
                         f"allowed: {', '.join(sorted(names - set(DERIVED)))}")
    if section in DERIVED:
        raise ValueError(f"{source}: {section!r} is set by {DERIVED[section]}")
    if not dot:
        if section in NESTED and not isinstance(value, dict):
            raise ValueError(f"{source}: {section} must be a mapping of "
                             f"{NESTED[section].__name__} fields, got {value!r}")
        config[section] = dict(value) if section in NESTED else value
        return
    if section not in NESTED:
        raise ValueError(f"{source}: {section!r} has no fields to set ({key!r}); only "
                         f"{', '.join(f'{n}.NAME' for n in NESTED)} do")
    allowed = _field_names(NESTED[section])
    if field not in allowed:
        raise ValueError(f"{source}: unknown key {key!r}; {section} has "
                         f"{', '.join(sorted(allowed))}")
    config.setdefault(section, {})[field] = value


def list_curves(args: argparse.Namespace) -> int:
    """`curve-env curves`: one line per built-in curve."""
    from curve_env.curves import builtin
    from curve_env.env import CurveTrackingEnv

    rows = [("name", "kind", "length [m]", "u_d [m]", "capacity N")]
    for name in builtin.available():
        env = CurveTrackingEnv(curves=(name,), n_robots=0)  # the env decides u_d and N
        rows.append((name, builtin.kind(name), f"{env.lengths[0]:.3f}",
                     f"{env.spacings[0]:.3f}", str(int(env.capacities[0]))))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        print("  ".join(c.ljust(w) if i < 2 else c.rjust(w)
                        for i, (c, w) in enumerate(zip(r, widths))).rstrip())
    return 0


def format_table(metrics: dict) -> str:
    """The metrics as aligned `key  value  unit` lines; nested dicts as `key[name]`."""
    lines: list[tuple[str, str, str]] = []
    for key, value in metrics.items():
        unit = UNITS.get(key, "")
        if isinstance(value, dict):
            if not value:
                lines.append((key, "-", unit))
            for sub, v in value.items():
                lines.append((f"{key}[{sub}]", _fmt(v), unit))
        else:
            lines.append((key, _fmt(value), unit))
    wk = max(len(k) for k, _, _ in lines)
    wv = max(len(v) for _, v, _ in lines)
    return "\n".join(f"{k.ljust(wk)}  {v.rjust(wv)}  {u}".rstrip() for k, v, u in lines)


def read_text(path: Path, what: str) -> str:
    """The UTF-8 text of `path`, a regular file of at most MAX_FILE_BYTES (`curve_env.files`);
    ValueError naming `what` otherwise (a FIFO or device would block or never end)."""
    return files.read_text(path, MAX_FILE_BYTES, what)


def read_mapping(path: Path, what: str) -> dict[str, Any]:
    """A YAML (.yaml, .yml) or JSON (.json) file holding a mapping, as a dict."""
    suffix = path.suffix.lower()
    if suffix not in (".json", ".yaml", ".yml"):
        raise ValueError(f"{what}: expected a .yaml, .yml or .json file, got {suffix or 'no'} "
                         "suffix")
    text = read_text(path, what)
    try:
        if suffix == ".json":
            doc = json.loads(text)
        else:
            try:
                import yaml
            except ImportError as err:
                raise ImportError(f"{what}: reading YAML needs pyyaml: pip install pyyaml "
                                  "(or give a .json file)", name="yaml") from err
            try:
                doc = yaml.safe_load(text)
            except yaml.YAMLError as err:
                mark = getattr(err, "problem_mark", None)
                where = "" if mark is None else f" at line {mark.line + 1} column {mark.column + 1}"
                problem = getattr(err, "problem", None) or type(err).__name__
                raise ValueError(f"{what}: invalid YAML{where}: {problem}") from None
    except json.JSONDecodeError as err:
        raise ValueError(f"{what}: invalid JSON at line {err.lineno} column {err.colno}: "
                         f"{err.msg}") from None
    except RecursionError:
        raise ValueError(f"{what}: nested too deeply") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{what}: expected a mapping of keys, got {type(doc).__name__}")
    return doc


def _fmt(value) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _episode(env, policy, recorder, seed: int, steps: int, quiet: bool) -> Iterator[None]:
    """Reset and step `env` under `policy`, recording every step; yields after each."""
    from tqdm import tqdm

    obs, _ = env.reset(seed=seed)
    policy.reset()
    recorder.record(env)
    if env.render_mode == "human":
        env.render()
    yield
    with tqdm(total=steps, unit="step", desc="simulating", file=sys.stderr, delay=2.0,
              mininterval=0.5, disable=quiet, leave=False) as bar:
        while env.agents:
            actions = policy({a: obs[a] for a in env.agents})
            obs, rewards, _, _, _ = env.step(actions)
            recorder.record(env, rewards)
            bar.update(1)
            yield


class ZeroPolicy:
    """Every robot stands still and sends nothing."""

    def __init__(self, env) -> None:
        self._still = env.encode_action(np.zeros(2))

    def reset(self) -> None:
        """Nothing to reset."""

    def __call__(self, obs: dict) -> dict:
        return {a: self._still.copy() for a in obs}


def _policy(kind: str, env, preset: str):
    if kind == "zero":
        return ZeroPolicy(env)
    try:
        from baselines import ReferencePolicy
    except ImportError as err:
        raise ImportError(
            f"the reference policy (baselines.ReferencePolicy) cannot be imported: {err}; "
            "run from the project root or install the project, or use --policy zero"
        ) from None
    return ReferencePolicy(env, preset=preset)


def _check_outputs(args: argparse.Namespace) -> None:
    """Refuse bad output paths, and missing writers, before a long run rather than after it."""
    from curve_env.video import SUFFIXES

    if args.render and args.video:
        raise ValueError("--render and --video cannot be combined (one render mode per run)")
    if args.video and args.video.suffix.lower() not in SUFFIXES:
        raise ValueError(f"--video must end in one of {', '.join(SUFFIXES)}, "
                         f"got {str(args.video)!r}")
    if args.plot and args.plot.suffix.lower() != ".png":
        raise ValueError(f"--plot must end in .png, got {str(args.plot)!r}")
    seen: dict[Path, str] = {}
    for flag in ("json", "plot", "video"):
        path = getattr(args, flag)
        if path is None:
            continue
        _check_writable(path, f"--{flag} {str(path)!r}")
        other = seen.setdefault(path.resolve(), flag)
        if other != flag:
            raise ValueError(f"--{flag} and --{other} name the same file {str(path)!r}")
    if args.plot and importlib.util.find_spec("matplotlib") is None:
        raise ImportError("matplotlib is needed for --plot: pip install 'curve_env[render]'",
                          name="matplotlib")
    if args.video and importlib.util.find_spec("imageio") is None:
        raise ImportError("imageio is needed for --video: pip install 'curve_env[render]'",
                          name="imageio")


def _check_writable(path: Path, what: str) -> None:
    """`path` can be created or overwritten as a regular file."""
    if path.is_dir():
        raise ValueError(f"{what} is a directory")
    if path.exists() and not path.is_file():
        raise ValueError(f"{what} exists and is not a regular file")
    parent = path.resolve().parent
    if not parent.is_dir():
        raise ValueError(f"{what}: directory {str(parent)!r} does not exist")
    if path.exists() and not os.access(path, os.W_OK):
        raise ValueError(f"{what} is not writable")
    if not path.exists() and not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"{what}: directory {str(parent)!r} is not writable")


def _check_curve(spec: str) -> None:
    from curve_env.curves import available

    if spec in available():
        return
    path = Path(spec)
    if not path.exists():
        raise ValueError(f"curve {spec!r} is neither a built-in curve "
                         f"({', '.join(available())}) nor an existing file")
    if not path.is_file():
        raise ValueError(f"curve {spec!r} is not a regular file")


def _schedule(text: str) -> list:
    """A schedule from a JSON string or a file holding one (validated later by the env)."""
    source = "--schedule"
    if not text.lstrip().startswith("[") and Path(text).exists():
        source = f"--schedule file {text!r}"
        text = read_text(Path(text), source)
    try:
        events = json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"{source} is neither a JSON list nor a file holding one: {err}") from None
    except RecursionError:
        raise ValueError(f"{source}: nested too deeply") from None
    if not isinstance(events, list):
        raise ValueError(f"{source} must be a JSON list of events like "
                         f'{{"t": 20, "add": 2}}, got {type(events).__name__}')
    return events


def _assignment(text: str) -> tuple[str, Any]:
    """KEY=VALUE -> (KEY, VALUE parsed as JSON, else the string)."""
    key, eq, raw = text.partition("=")
    key = key.strip()
    if not eq or not key:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        value = json.loads(raw, parse_constant=_no_constant)
    except (ValueError, RecursionError):  # JSONDecodeError is a ValueError; so are big ints
        value = raw
    return key, value


def _no_constant(name: str):
    raise ValueError(f"{name} is not a finite number")


def _positive(text: str) -> float:
    x = _float(text)
    if not x > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return x


def _non_negative(text: str) -> float:
    x = _float(text)
    if not x >= 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return x


def _float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return x


def _bounded_int(low: int, high: int):
    """An argparse type: an integer in [low, high]."""

    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not an integer: {text[:40]!r}") from None
        if not low <= n <= high:
            raise argparse.ArgumentTypeError(f"must be in [{low}, {high}], got {text[:40]!r}")
        return n

    return parse
