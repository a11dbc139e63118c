"""Episode figure (PNG): trajectories over the arena, and distance, spacing and speed over time.

matplotlib is part of the `render` extra and is imported lazily; no pyplot, no global backend.

Left: the arena and its walls, each curve in its own colour with arrows in the travel direction,
each robot's path coloured by the curve it is admitted to (grey while it is not), a ring at its
start and a disc of the robot's size at its end. Right, over time [s]:

1. |distance| of each admitted robot to its curve [m] (log scale);
2. the smallest ring gap on each curve over u_d (1 = the desired spacing);
3. each admitted robot's along-curve speed [m/s], with the mean desired speed dashed.

A dotted vertical line marks the settling time.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from curve_env.metrics import EpisodeRecorder, Rows, curve_keys

COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
           "#7f7f7f", "#bcbd22", "#17becf")
"""tab10, one per curve (the renderer uses the same order)"""
UNADMITTED = "#b0b0b0"
ARROWS_PER_CURVE = 8
DISTANCE_FLOOR = 1e-4
"""lower limit of the distance axis [m]; smaller distances are drawn at it"""


def _figure_class():
    try:
        from matplotlib.collections import LineCollection
        from matplotlib.figure import Figure
    except ImportError as err:
        raise ImportError(
            "matplotlib is needed for plots: pip install 'curve_env[render]'", name="matplotlib"
        ) from err
    return Figure, LineCollection


def plot_episode(recorder: EpisodeRecorder, env, path: str | Path, settle: float | None = None,
                 title: str | None = None) -> Path:
    """Draw the recorded episode of `env` and save it as a PNG at `path`; returns the path."""
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"plot path must end in .png, got {str(path)!r}")
    Figure, LineCollection = _figure_class()
    rows = recorder.rows()
    names = curve_keys(env)
    fig = Figure(figsize=(14, 6.4), dpi=110, layout="constrained")
    grid = fig.add_gridspec(3, 2, width_ratios=(1.25, 1.0))
    arena = fig.add_subplot(grid[:, 0])
    dist_ax = fig.add_subplot(grid[0, 1])
    gap_ax = fig.add_subplot(grid[1, 1], sharex=dist_ax)
    speed_ax = fig.add_subplot(grid[2, 1], sharex=dist_ax)

    _draw_arena(arena, env, names, rows, LineCollection)
    _draw_distance(dist_ax, rows)
    _draw_gaps(gap_ax, rows, names)
    _draw_speed(speed_ax, rows)
    for ax in (dist_ax, gap_ax, speed_ax):
        ax.grid(True, alpha=0.3)
        if settle is not None and settle > 0:
            ax.axvline(settle, color="k", ls=":", lw=1)
    if settle is not None and settle > 0:
        dist_ax.text(settle, 1.0, " settle", transform=dist_ax.get_xaxis_transform(),
                     va="bottom", ha="left", fontsize=8)
    for ax in (dist_ax, gap_ax):
        ax.tick_params(labelbottom=False)
    speed_ax.set_xlabel("time [s]")
    speed_ax.set_xlim(rows.time[0], max(rows.time[-1], rows.time[0] + 1e-6))
    if title is None:
        title = (f"{', '.join(names)}: {np.unique(rows.slots).size} robots, "
                 f"{rows.time[-1]:.1f} s, {env.cfg.actuation}")
    fig.suptitle(title)
    fig.savefig(path, format="png")
    return path


def _colour(curve: int) -> str:
    return COLOURS[curve % len(COLOURS)]


def _robot_series(rows: Rows, values: np.ndarray):
    """(slot, curve, times, values with NaN where not admitted) for each robot ever admitted."""
    t = rows.time[rows.step]
    for s in np.unique(rows.slots):
        m = rows.slots == s
        adm = rows.assigned[m]
        if not (adm >= 0).any():
            continue
        y = np.where(adm >= 0, values[m], np.nan)
        yield int(s), int(adm[adm >= 0][-1]), t[m], y


def _draw_arena(ax, env, names, rows: Rows, LineCollection) -> None:
    w, h = env.cfg.arena
    ax.add_patch(_rectangle(w, h))
    for i, curve in enumerate(env.curves):
        v = np.vstack([curve.vertices, curve.vertices[:1]])
        ax.plot(v[:, 0], v[:, 1], color=_colour(i), lw=2.2, alpha=0.9, label=names[i], zorder=2)
        for u in curve.length * (np.arange(ARROWS_PER_CURVE) + 0.5) / ARROWS_PER_CURVE:
            p, t = curve.point(u), curve.tangent(u)
            ax.annotate("", xy=p + 0.05 * t, xytext=p, zorder=3,
                        arrowprops={"arrowstyle": "-|>", "color": _colour(i), "lw": 2,
                                    "mutation_scale": 16})
    radius = env.cfg.robot.radius
    for s in np.unique(rows.slots):
        m = rows.slots == s
        p, adm = rows.position[m], rows.assigned[m]
        if p.shape[0] >= 2:
            seg = np.stack([p[:-1], p[1:]], axis=1)
            cols = [_colour(a) if a >= 0 else UNADMITTED for a in adm[1:]]
            ax.add_collection(LineCollection(seg, colors=cols, linewidths=1.0, alpha=0.75,
                                             zorder=4))
        ax.plot(*p[0], "o", ms=5, mfc="none", mec="0.35", zorder=5)
        end = _colour(adm[-1]) if adm[-1] >= 0 else UNADMITTED
        ax.add_patch(_disc(p[-1], radius, end))
    ax.plot([], [], "o", ms=5, mfc="none", mec="0.35", label="start")
    ax.plot([], [], "-", color=UNADMITTED, label="not admitted")
    ax.set_xlim(-0.03, w + 0.03)
    ax.set_ylim(-0.03, h + 0.03)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.07), ncol=len(names) + 2, fontsize=9,
              frameon=False)


def _rectangle(w: float, h: float):
    from matplotlib.patches import Rectangle

    return Rectangle((0, 0), w, h, fill=False, lw=3, ec="0.2", zorder=1)


def _disc(centre, radius: float, colour: str):
    from matplotlib.patches import Circle

    return Circle(centre, radius, fc=colour, ec="k", lw=0.8, zorder=6)


def _draw_distance(ax, rows: Rows) -> None:
    absd = np.maximum(np.abs(rows.distance), DISTANCE_FLOOR)
    drawn = False
    for _, c, t, y in _robot_series(rows, absd):
        ax.plot(t, y, color=_colour(c), lw=0.8, alpha=0.7)
        drawn = True
    ax.set_yscale("log")
    ax.set_ylim(DISTANCE_FLOOR * 0.8, 1.5)
    ax.set_ylabel("|distance| [m]")
    if not drawn:
        _empty(ax)


def _draw_gaps(ax, rows: Rows, names) -> None:
    ratio = rows.ring_gap.min(axis=1) / rows.spacing
    ok = (rows.assigned >= 0) & rows.has_ring
    n_steps = rows.time.size
    drawn = False
    for c, name in enumerate(names):
        m = ok & (rows.assigned == c)
        if not m.any():
            continue
        per_step = np.full(n_steps, np.inf)
        np.minimum.at(per_step, rows.step[m], ratio[m])
        per_step[~np.isfinite(per_step)] = np.nan
        ax.plot(rows.time, per_step, color=_colour(c), lw=1.3, label=name)
        drawn = True
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_ylim(0.0, 1.6)
    ax.set_ylabel("min gap / $u_d$")
    if drawn:
        ax.legend(loc="lower right", fontsize=8)
    else:
        _empty(ax)


def _draw_speed(ax, rows: Rows) -> None:
    drawn = False
    for _, c, t, y in _robot_series(rows, rows.along_speed):
        ax.plot(t, y, color=_colour(c), lw=0.8, alpha=0.6)
        drawn = True
    adm = rows.assigned >= 0
    if adm.any():
        n = np.bincount(rows.step[adm], minlength=rows.time.size)
        total = np.bincount(rows.step[adm], weights=rows.desired_speed[adm],
                            minlength=rows.time.size)
        desired = np.where(n > 0, total / np.maximum(n, 1), np.nan)
        ax.plot(rows.time, desired, "k--", lw=1.2, label="desired")
        ax.legend(loc="lower right", fontsize=8)
    ax.set_ylabel("along-curve speed [m/s]")
    if not drawn:
        _empty(ax)


def _empty(ax) -> None:
    ax.text(0.5, 0.5, "no admitted robots", transform=ax.transAxes, ha="center", va="center",
            color="0.4")
