"""Evaluate policies side by side on identical episodes: `python -m training.evaluate`.

```bash
python -m training.evaluate --policy reference --policy random --policy zero \
    --policy runs/circle__ppo__0__1700000000/model.zip \
    --curve circle --curve ellipse --robots 6 --episodes 5 --seed 1000 \
    --json training/results/eval.json --plot training/results --run-dir runs/circle__ppo__0__...
```

Every policy runs on the same grid of episodes: for each curve (`--curve`, repeatable, may
include curves the model was not trained on), each robot count (`--robots`, repeatable) and each
of `--episodes` seeds `seed, seed + 1, ...`, the env is reset with that seed, so all policies
start from the same poses. Metrics come from `curve_env.metrics.compute` per episode; the table
shows mean ± std over all episodes of the grid; the JSON holds one object per policy, keyed by
its printed name, with every `curve_env.metrics` key (means over episodes; dict-valued keys are
averaged per entry), plus `"std"` (spreads), `"episodes"` (per-episode metrics) and `"seeds"`.

Models are SB3 `.zip` files, loaded without unpickling: the policy is rebuilt from the run's
`config.json` and only its weights are read (`training.policies`). `--trust-model` lets SB3's
own `load` unpickle the zip instead (it can run arbitrary code: only for files you trust); a
foreign SB3 zip without a curve_env `config.json` loads only that way.

Every argument is checked before the first episode (policies loaded, every curve and robot
count built once, output paths writable and distinct); bad input ends in `error: ...` on
stderr with exit status 2.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import curve_env
from curve_env.metrics import EpisodeRecorder, compute
from training.cli import (
    check_float,
    check_int,
    check_output_dir,
    check_output_file,
    check_sections,
    fail,
    parse_given,
)

MAX_EPISODES = 10_000
"""episodes per curve and robot count"""
MAX_SECONDS = 86_400.0
"""longest episode [s]"""
PLOT_FILES = ("metrics.png", "trajectories.png", "learning_curve.png")

TABLE_KEYS = (
    "curve_distance_mean", "curve_distance_max", "spacing_min_ratio", "speed_mean", "speed_cv",
    "speed_error", "contacts", "wall_contacts", "min_separation", "admitted", "refused",
    "messages_total", "messages_per_admission_max", "return_mean", "reward_terms",
)
"""metrics shown in the printed table (dict-valued ones expand to one row per entry)"""


@dataclass
class Args:
    policy: list[str] = field(default_factory=lambda: ["reference", "random", "zero"])
    """policies to compare: reference, random, zero or a model .zip path (repeatable)"""
    episodes: int = 3
    """episodes (seeds) per curve and robot count"""
    seed: int = 1000
    """first seed; episode k uses seed + k (choose seeds not used in training)"""
    curve: list[str] = field(default_factory=lambda: ["circle"])
    """curves to evaluate on, one at a time (repeatable; built-in names or files)"""
    robots: list[int] = field(default_factory=lambda: [6])
    """robot counts (repeatable)"""
    seconds: float = 60.0
    """episode length [s]"""
    settle: float = 30.0
    """settling time [s] before tracking metrics count (see curve_env.metrics)"""
    actuation: str | None = None
    """'unicycle' or 'holonomic' (default: the config's, else unicycle)"""
    config: str | None = None
    """training config (a packaged name such as circle, or a YAML path) whose `env` section sets
    the other env options (e.g. reward weights)"""
    comms: str = "reference"
    """messages of random/zero: 'reference' or 'none'"""
    json: str | None = None
    """write the results here"""
    plot: str | None = None
    """write figures (metric bars, trajectories, learning curve) into this directory"""
    run_dir: str | None = None
    """a training run directory: its progress.csv / eval.csv give the learning curve figure"""
    video: str | None = None
    """write one mp4/gif per policy of the first episode into this directory"""
    trust_model: bool = False
    """load model .zip files with SB3's `load`, which unpickles them (runs code in the file)"""


def run_episode(policy, env_config: dict[str, Any], seed: int, settle: float,
                keep_trajectory: bool = False) -> tuple[dict, np.ndarray | None]:
    """One episode of `policy` on a fresh env; (metrics, positions (T, max_robots, 2) or None)."""
    env = curve_env.parallel_env(**env_config)
    try:
        obs, _ = env.reset(seed=seed)
        policy.reset(env, seed=seed)
        rec = EpisodeRecorder()
        rec.record(env)
        traj = [] if keep_trajectory else None
        while env.agents:
            obs, rewards, _, _, _ = env.step(policy(obs))
            rec.record(env, rewards)
            if traj is not None:
                traj.append(_positions(env))
            if not env.agents:
                break
        metrics = compute(rec, env, settle=settle)
        return metrics, (np.stack(traj) if traj else None)
    finally:
        env.close()


def _positions(env) -> np.ndarray:
    out = np.full((len(env.possible_agents), 2), np.nan)
    rec = env.record
    out[rec.slots] = rec.position
    return out


def episode_grid(curves: list[str], robots: list[int], episodes: int, seed: int
                 ) -> list[tuple[str, int, int]]:
    """(curve, robot count, seed) for every episode, identical for every policy."""
    return [(c, n, seed + k) for c in curves for n in robots for k in range(episodes)]


def env_config_for(base: dict[str, Any], curve: str, n_robots: int, seconds: float) -> dict:
    cfg = dict(base)
    cfg.pop("schedule", None)
    cfg.pop("max_robots", None)
    dt = float(cfg.get("control_dt", 0.05))
    cfg.update(curves=[curve], n_robots=n_robots, max_cycles=max(1, int(round(seconds / dt))))
    return cfg


def evaluate_policies(policies: list, grid: list[tuple[str, int, int]], base_env: dict[str, Any],
                      seconds: float, settle: float, keep_trajectory: bool = False) -> dict:
    """{policy name: {"episodes": [...], "trajectory": first episode's positions}}."""
    results: dict[str, dict] = {}
    for pol in policies:
        eps, first_traj = [], None
        for i, (curve, n, seed) in enumerate(grid):
            cfg = env_config_for(base_env, curve, n, seconds)
            m, traj = run_episode(pol, cfg, seed, settle, keep_trajectory and i == 0)
            m.update(curve=curve, n_robots=n, seed=seed)
            eps.append(m)
            first_traj = traj if traj is not None else first_traj
        results[unique_name(pol.name, results)] = {"episodes": eps, "trajectory": first_traj}
    return results


def unique_name(name: str, taken: dict) -> str:
    out, k = name, 2
    while out in taken:
        out, k = f"{name}#{k}", k + 1
    return out


# ------------------------------------------------------------------------ aggregation
def aggregate(episodes: list[dict]) -> tuple[dict, dict]:
    """(means, stds) over episodes; dicts are averaged per entry, None values are skipped."""
    keys = [k for k in episodes[0] if k not in ("curve", "n_robots", "seed")]
    means, stds = {}, {}
    for k in keys:
        vals = [e.get(k) for e in episodes]
        if any(isinstance(v, dict) for v in vals):
            sub = sorted({s for v in vals if isinstance(v, dict) for s in v})
            means[k], stds[k] = {}, {}
            for s in sub:
                m, sd = _mean_std([v.get(s) if isinstance(v, dict) else None for v in vals])
                means[k][s], stds[k][s] = m, sd
        else:
            means[k], stds[k] = _mean_std(vals)
    return means, stds


def _mean_std(vals: list) -> tuple[float | None, float | None]:
    xs = [float(v) for v in vals if isinstance(v, (int, float)) and not isinstance(v, bool)
          and math.isfinite(float(v))]
    if not xs:
        return None, None
    return float(np.mean(xs)), float(np.std(xs))


def summary(results: dict) -> dict:
    """The JSON document: one object per policy with the metric means, `std`, `episodes`."""
    out = {}
    for name, r in results.items():
        means, stds = aggregate(r["episodes"])
        out[name] = {**means, "std": stds, "seeds": [e["seed"] for e in r["episodes"]],
                     "grid": [[e["curve"], e["n_robots"], e["seed"]] for e in r["episodes"]],
                     "episodes": r["episodes"]}
    return out


def table_rows(doc: dict) -> list[tuple[str, list[str]]]:
    """(metric label, one 'mean ± std' cell per policy) rows of the printed table."""
    names = list(doc)
    rows = []
    for k in TABLE_KEYS:
        first = doc[names[0]].get(k)
        subs = sorted({s for n in names if isinstance(doc[n].get(k), dict) for s in doc[n][k]})
        if isinstance(first, dict) or subs:
            for s in subs:
                rows.append((f"{k}[{s}]", [_cell(doc[n].get(k, {}).get(s),
                                                 doc[n]["std"].get(k, {}).get(s)) for n in names]))
        else:
            rows.append((k, [_cell(doc[n].get(k), doc[n]["std"].get(k)) for n in names]))
    return rows


def _cell(m, s) -> str:
    if m is None:
        return "n/a"
    fmt = (lambda x: f"{x:.4g}")
    return f"{fmt(m)} ± {fmt(s or 0.0)}"


def format_table(doc: dict) -> str:
    """A Markdown table: metrics as rows, policies as columns."""
    names = list(doc)
    rows = table_rows(doc)
    header = ["metric"] + names
    widths = [max(len(header[0]), *(len(r[0]) for r in rows))]
    widths += [max(len(n), *(len(r[1][i]) for r in rows)) for i, n in enumerate(names)]
    line = lambda cells: "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths)) + " |"
    out = [line(header), "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    out += [line([label] + cells) for label, cells in rows]
    return "\n".join(out)


# ------------------------------------------------------------------------------ plots
def plot_metric_bars(doc: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = ["curve_distance_mean", "spacing_min_ratio", "speed_error", "contacts",
            "min_separation", "return_mean"]
    names = list(doc)
    fig, axes = plt.subplots(1, len(keys), figsize=(2.6 * len(keys), 3.0))
    for ax, k in zip(axes, keys):
        m = [doc[n].get(k) for n in names]
        s = [doc[n]["std"].get(k) for n in names]
        x = np.arange(len(names))
        ax.bar(x, [v if v is not None else 0.0 for v in m],
               yerr=[v if v is not None else 0.0 for v in s], color=[f"C{i}" for i in x], capsize=3)
        for xi, v in zip(x, m):
            if v is None:
                ax.text(xi, 0, "n/a", ha="center", va="bottom", fontsize=7)
        ax.set_xticks(x, [n[:14] for n in names], rotation=45, ha="right", fontsize=7)
        ax.set_title(k, fontsize=8)
        ax.tick_params(axis="y", labelsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def plot_trajectories(results: dict, base_env: dict, grid: list, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curve, n, seed = grid[0]
    env = curve_env.parallel_env(**env_config_for(base_env, curve, n, 1.0))
    names = [k for k, r in results.items() if r["trajectory"] is not None]
    fig, axes = plt.subplots(1, len(names), figsize=(3.0 * len(names), 2.6), squeeze=False)
    for ax, name in zip(axes[0], names):
        for c in env.curves:
            v = np.vstack([c.vertices, c.vertices[:1]])
            ax.plot(v[:, 0], v[:, 1], "k-", lw=0.8)
        tr = results[name]["trajectory"]
        for s in range(tr.shape[1]):
            ax.plot(tr[:, s, 0], tr[:, s, 1], lw=0.6)
        ax.set_xlim(0, env.cfg.arena[0])
        ax.set_ylim(0, env.cfg.arena[1])
        ax.set_aspect("equal")
        ax.set_title(f"{name[:24]}\n{curve}, {n} robots, seed {seed}", fontsize=7)
        ax.tick_params(labelsize=6)
    env.close()
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def plot_learning_curve(run_dir: Path, path: Path) -> bool:
    """Episode return (progress.csv) and periodic tracking metrics (eval.csv) vs timesteps."""
    import csv

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def read(p: Path) -> list[dict]:
        if not p.is_file():
            return []
        with p.open() as f:
            return list(csv.DictReader(f))

    prog, ev = read(run_dir / "progress.csv"), read(run_dir / "eval.csv")
    if not prog and not ev:
        return False
    fig, axes = plt.subplots(1, 3, figsize=(10.5, 3.0))

    def series(rows, x, y):
        pts = [(float(r[x]), float(r[y])) for r in rows if r.get(x) and r.get(y)]
        return zip(*pts) if pts else ((), ())

    xs, ys = series(prog, "time/total_timesteps", "rollout/ep_rew_mean")
    axes[0].plot(list(xs), list(ys))
    axes[0].set_title("training: robot-episode return", fontsize=8)
    for key, ax, label in (("curve_distance_mean", axes[1], "eval: curve distance mean [m]"),
                           ("spacing_min_ratio", axes[2], "eval: min spacing / u_d")):
        xs, ys = series(ev, "timesteps", key)
        ax.plot(list(xs), list(ys), "o-", ms=3)
        ref = [float(r[f"reference_{key}"]) for r in ev if r.get(f"reference_{key}")]
        if ref:
            ax.axhline(ref[0], color="k", ls="--", lw=0.8, label="reference")
            ax.legend(fontsize=7)
        ax.set_title(label, fontsize=8)
    axes[1].set_yscale("log")
    for ax in axes:
        ax.set_xlabel("timesteps (robot steps)", fontsize=7)
        ax.tick_params(labelsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return True


def write_videos(policies: list, names: list[str], base_env: dict, grid: list, seconds: float,
                 out_dir: Path) -> None:
    """One video per policy of the grid's first episode (needs pygame-ce and imageio).

    One env (and renderer) serves every policy, reset with the same seed, so every video shows
    the same episode start.
    """
    from curve_env.video import write_video

    curve, n, seed = grid[0]
    cfg = env_config_for(base_env, curve, n, seconds)
    cfg["render_mode"] = "rgb_array"
    env = curve_env.parallel_env(**cfg)
    try:
        for pol, name in zip(policies, names):
            obs, _ = env.reset(seed=seed)
            pol.reset(env, seed=seed)
            frames = [env.render()]
            while env.agents:
                obs, *_ = env.step(pol(obs))
                frames.append(env.render())
            safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)
            write_video(frames, out_dir / f"{safe}.mp4", fps=env.metadata["render_fps"])
    finally:
        env.close()


# ------------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> dict:
    """The command line; bad input: `error: ...` on stderr and exit status 2."""
    import torch

    torch.set_num_threads(1)
    args = Args(**parse_given(Args, argv, __doc__.split("\n\n")[0]))
    try:
        base_env, policies, grid = prepare(args)
    except ValueError as e:
        fail(str(e))
    results = evaluate_policies(policies, grid, base_env, args.seconds, args.settle,
                                keep_trajectory=bool(args.plot))
    doc = summary(results)
    print(f"{len(grid)} episodes per policy: curves {args.curve}, robots {args.robots}, "
          f"seeds {args.seed}..{args.seed + args.episodes - 1}, {args.seconds} s, "
          f"settle {args.settle} s")
    print(format_table(doc))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=1))
    if args.plot:
        out = Path(args.plot)
        out.mkdir(parents=True, exist_ok=True)
        plot_metric_bars(doc, out / "metrics.png")
        plot_trajectories(results, base_env, grid, out / "trajectories.png")
        if args.run_dir:
            plot_learning_curve(Path(args.run_dir), out / "learning_curve.png")
    if args.video:
        Path(args.video).mkdir(parents=True, exist_ok=True)
        write_videos(policies, list(results), base_env, grid, args.seconds, Path(args.video))
    return doc


def prepare(args: Args) -> tuple[dict[str, Any], list, list[tuple[str, int, int]]]:
    """(base env config, loaded policies, episode grid), every argument checked first.

    Raises ValueError naming the flag for anything the run would fail on later.
    """
    from training.policies import load_policy

    check_int("episodes", args.episodes, 1, MAX_EPISODES)
    check_int("seed", args.seed, 0, 2**32 - 1 - args.episodes)
    check_float("seconds", args.seconds, 0.0, MAX_SECONDS, open_low=True)
    check_float("settle", args.settle, 0.0, args.seconds)
    if args.settle >= args.seconds:
        raise ValueError(f"--settle ({args.settle}) must be shorter than --seconds ({args.seconds})")
    if args.comms not in ("reference", "none"):
        raise ValueError(f"--comms must be 'reference' or 'none', got {args.comms!r}")
    if not args.policy or not args.curve or not args.robots:
        raise ValueError("--policy, --curve and --robots each need at least one value")
    base_env: dict[str, Any] = {}
    if args.config:
        from training.configs import load_config

        env = check_sections("config", args.config, load_config(args.config)).get("env", {})
        base_env.update(env)
    if args.actuation is not None:
        base_env["actuation"] = args.actuation
    _check_outputs(args)
    grid = episode_grid(args.curve, args.robots, args.episodes, args.seed)
    for curve in args.curve:  # every env of the grid builds (bad curve, robot count, option)
        for n in args.robots:
            check_int("robots", n, 1, 10**6)
            try:
                curve_env.parallel_env(**env_config_for(base_env, curve, n, args.seconds)).close()
            except (ValueError, TypeError) as e:
                raise ValueError(f"--curve {curve!r} --robots {n}: {e}") from None
    policies = []
    for spec in args.policy:
        try:
            policies.append(load_policy(spec, comms=args.comms, trust=args.trust_model))
        except ValueError as e:
            raise ValueError(f"--policy {spec!r}: {e}") from None
    return base_env, policies, grid


def _check_outputs(args: Args) -> None:
    """Output paths writable, and none of them an input or another output."""
    inputs = {Path(p).resolve() for p in args.policy if Path(p).is_file()}
    if args.config:
        inputs.add(Path(args.config).resolve())
    taken: dict[Path, str] = {}
    if args.json:
        path = check_output_file("json", args.json).resolve()
        taken[path] = "--json"
    if args.plot:
        out = check_output_dir("plot", args.plot).resolve()
        for name in PLOT_FILES:
            if out / name in taken:
                raise ValueError(f"--plot {args.plot!r} would overwrite the --json file {name}")
            taken[out / name] = "--plot"
    if args.video:
        check_output_dir("video", args.video)
        import importlib.util

        missing = [m for m in ("pygame", "imageio") if importlib.util.find_spec(m) is None]
        if missing:
            raise ValueError(f"--video needs {' and '.join(missing)} (pip install pygame-ce imageio)")
    if args.run_dir is not None:
        if not Path(args.run_dir).is_dir():
            raise ValueError(f"--run-dir {args.run_dir!r} is not a directory")
        if not args.plot:
            raise ValueError("--run-dir only feeds the learning-curve figure of --plot")
    for path, name in taken.items():
        if path in inputs:
            raise ValueError(f"{name} {str(path)!r} is one of the input files")


if __name__ == "__main__":
    main()
