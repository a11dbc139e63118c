"""`curve-env` (also `python -m curve_env`): run the reference controller, list the curves.

```
curve-env run                                   # reference policy, 6 robots on the circle, 60 s
curve-env run --curve peanut --curve circle --robots 20 --seconds 120 --json out.json
curve-env run --schedule '[{"t": 20, "add": 2}, {"t": 40, "remove": 1}]' --plot run.png
curve-env curves                                # built-in curves: kind, length, u_d, capacity
```

`run` prints the metrics of `curve_env.metrics.compute` as a table (`--json PATH` writes them).
Bad arguments and invalid settings (a ValueError from the env or a curve file) end with a
one-line `error: ...` and exit status 2; a missing optional dependency with exit status 1.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from curve_env.config import ACTUATIONS, EnvConfig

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


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `curve-env` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args, args.subparser)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except ImportError as err:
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
        description="Run an episode and print its metrics (see curve_env.metrics).")
    run_p.add_argument("--curve", action="append", metavar="NAME_OR_FILE",
                       help="a built-in curve name or a curve file (.json, .csv, .svg); repeat "
                            "for several curves, in preference order (default: circle)")
    run_p.add_argument("--robots", type=_count, default=6, help="robots at the start (default 6)")
    run_p.add_argument("--seconds", type=_positive, default=60.0,
                       help="episode length [s] (default 60)")
    run_p.add_argument("--seed", type=int, default=0, help="random seed of reset (default 0)")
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
    run_p.add_argument("--json", type=Path, metavar="PATH", help="write the metrics as JSON")
    run_p.add_argument("--plot", type=Path, metavar="PATH",
                       help="write a PNG: trajectories, distance, spacing and speed over time")
    run_p.add_argument("--video", type=Path, metavar="PATH", help="write a video (.mp4 or .gif)")
    run_p.add_argument("--render", action="store_true", help="show the episode in a window")
    run_p.add_argument("--quiet", action="store_true", help="no progress bar")
    run_p.set_defaults(func=run, subparser=run_p)

    curves_p = sub.add_parser("curves", help="list the built-in curves",
                              description="List the built-in curves with their length, "
                                          "default spacing u_d and capacity N = L / u_d.")
    curves_p.set_defaults(func=list_curves, subparser=curves_p)
    return parser


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """`curve-env run`: simulate, print the metrics table, write the requested files."""
    from curve_env.env import CurveTrackingEnv
    from curve_env.metrics import EpisodeRecorder, compute

    _check_outputs(args, parser)
    settle = 0.5 * args.seconds if args.settle is None else args.settle
    if settle > args.seconds:
        parser.error(f"--settle {settle} s is longer than the episode (--seconds {args.seconds})")
    for curve in args.curve or ():
        _check_curve(curve)
    actuation = args.actuation or ("holonomic" if args.preset == "paper" else "unicycle")
    config = {"curves": tuple(args.curve or ["circle"]), "n_robots": args.robots,
              "actuation": actuation, "schedule": _schedule(args.schedule)}
    if args.spacing is not None:
        config["spacing"] = args.spacing
    if args.speed is not None:
        config["desired_speed"] = args.speed
    if args.render:
        config["render_mode"] = "human"
    elif args.video:
        config["render_mode"] = "rgb_array"
    if args.preset == "paper":
        from baselines.presets import paper_env_config

        config = paper_env_config(**config)  # the paper's rate, resolution and speed
    control_dt = config.get("control_dt", EnvConfig.control_dt)
    steps = max(1, math.ceil(args.seconds / control_dt - 1e-9))
    env = CurveTrackingEnv(**config, max_cycles=steps)
    try:
        policy = _policy(args.policy, env, args.preset)
        recorder = EpisodeRecorder()
        episode = _episode(env, policy, recorder, args.seed, steps, quiet=args.quiet)
        if args.video:
            from curve_env.video import write_video

            write_video((env.render() for _ in episode), args.video,
                        fps=round(1.0 / control_dt))
        else:
            for _ in episode:
                pass
        metrics = compute(recorder, env, settle=settle)
        title = (f"{', '.join(c.name for c in env.curves)}: {args.robots} robots, "
                 f"{args.seconds:g} s, seed {args.seed}, {args.policy} policy "
                 f"({args.preset}), {actuation}")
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


def list_curves(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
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


def _check_outputs(args: argparse.Namespace, parser: argparse.ArgumentParser) -> None:
    """Refuse bad output paths before a long run rather than after it."""
    from curve_env.video import SUFFIXES

    if args.render and args.video:
        parser.error("--render and --video cannot be combined (one render mode per run)")
    if args.video and args.video.suffix.lower() not in SUFFIXES:
        parser.error(f"--video must end in one of {', '.join(SUFFIXES)}, got {str(args.video)!r}")
    if args.plot and args.plot.suffix.lower() != ".png":
        parser.error(f"--plot must end in .png, got {str(args.plot)!r}")
    for flag in ("json", "plot", "video"):
        path = getattr(args, flag)
        if path is not None and not path.resolve().parent.is_dir():
            parser.error(f"--{flag}: directory {str(path.parent)!r} does not exist")


def _check_curve(spec: str) -> None:
    from curve_env.curves import available

    if spec not in available() and not Path(spec).exists():
        raise ValueError(f"--curve {spec!r} is neither a built-in curve ({', '.join(available())}) "
                         "nor an existing file")


def _schedule(text: str | None) -> list:
    """A schedule from a JSON string or a file holding one (validated later by the env)."""
    if text is None:
        return []
    source = "--schedule"
    if not text.lstrip().startswith("[") and Path(text).is_file():
        source = f"--schedule file {text!r}"
        text = Path(text).read_text(encoding="utf-8")
    try:
        events = json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"{source} is neither a JSON list nor a file holding one: {err}") from None
    if not isinstance(events, list):
        raise ValueError(f"{source} must be a JSON list of events like "
                         f'{{"t": 20, "add": 2}}, got {type(events).__name__}')
    return events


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


def _count(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return n
