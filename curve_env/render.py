"""pygame-ce renderer: draws a `Snapshot` of the arena, curves, robots, trails and messages.

This is the only module that imports pygame, and it does so lazily (inside `Renderer`), so
`import curve_env.render` works without the `render` extra installed.

Modes
-----
| mode          | `draw` returns          | window |
|---------------|-------------------------|--------|
| `"rgb_array"` | `(H, W, 3)` uint8 frame | none; works headless (SDL dummy driver) |
| `"human"`     | `None`                  | a pygame window, paced at `fps` |

What is drawn
-------------
* the arena (origin lower-left, y up) and its walls;
* each curve in its own colour, with small arrowheads along it showing the travel direction
  (vertex order);
* trails: the last `TRAIL_LENGTH` positions of each robot slot, fading with age;
* messages delivered this step as lines from sender to receiver, coloured by type
  (request, reply, ring, claim);
* robots as discs with a heading line, filled with their assigned curve's colour
  (grey when not admitted);
* a text line with time and counts, if a font is available.
"""

from __future__ import annotations

import functools
import os
import sys
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

TRAIL_LENGTH = 100
"""positions kept per robot slot for its trail"""

_MODES = ("human", "rgb_array")
_MARGIN_PX = 10
_WALL_PX = 4
_ARROW_SPACING_PX = 120.0
_ARROW_SIZE_PX = 7.0
_TRAIL_CHUNKS = 5

_BACKGROUND = (250, 250, 247)
_OUTSIDE = (215, 215, 210)
_WALL = (60, 60, 60)
_UNASSIGNED = (150, 150, 150)
_REFUSED = (120, 40, 40)
_OUTLINE = (30, 30, 30)
_TEXT = (20, 20, 20)
# tab10: distinguishable and colour-blind tolerable
_CURVE_COLOURS = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
)
_LINK_COLOURS = {
    1: (0, 90, 255),    # request
    2: (0, 170, 80),    # reply
    3: (255, 150, 0),   # ring
    4: (220, 0, 60),    # claim
}
_LINK_OTHER = (120, 120, 120)
# 24-bit pixel masks putting the bytes in memory as R, G, B
_RGB_MASKS = (
    (0x0000FF, 0x00FF00, 0xFF0000, 0) if sys.byteorder == "little"
    else (0xFF0000, 0x00FF00, 0x0000FF, 0)
)


def _import_pygame():
    """pygame, or an ImportError that says which extra to install."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        import pygame
    except ImportError as err:
        raise ImportError(
            "pygame-ce is needed for rendering: pip install 'curve_env[render]'", name="pygame"
        ) from err
    return pygame


@dataclass(frozen=True)
class Snapshot:
    """What the renderer reads about one step; rows are the robots alive during it."""

    time: float
    """simulated time [s]"""
    position: NDArray[np.float64]
    """(n, 2) robot centres [m], arena frame (origin lower-left, y up)"""
    heading: NDArray[np.float64]
    """(n,) heading [rad], counter-clockwise from +x"""
    assigned: NDArray[np.int64]
    """(n,) index of the curve each robot is admitted to, -1 for none"""
    slots: NDArray[np.int64]
    """(n,) stable robot id (index in `possible_agents`), keys the trails"""
    links: NDArray[np.int64]
    """(m, 3) messages delivered this step: sender row, receiver row, type
    (1 request, 2 reply, 3 ring, 4 claim)"""
    refused: NDArray[np.bool_] | None = None
    """(n,) robots refused by a curve and admitted to none (drawn in their own colour), or None"""

    def __post_init__(self) -> None:
        n = len(self.position)
        if self.refused is not None and np.shape(self.refused) != (n,):
            raise ValueError(f"refused must be ({n},) like position, got {np.shape(self.refused)}")
        if np.shape(self.position) != (n, 2):
            raise ValueError(f"position must be (n, 2), got shape {np.shape(self.position)}")
        for name in ("heading", "assigned", "slots"):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(
                    f"{name} must be ({n},) like position, got shape {np.shape(getattr(self, name))}"
                )
        if np.ndim(self.links) != 2 or np.shape(self.links)[1] != 3:
            raise ValueError(f"links must be (m, 3), got shape {np.shape(self.links)}")


@functools.lru_cache(maxsize=256)
def _blend(colour: tuple[int, int, int], weight: float) -> tuple[int, int, int]:
    """`colour` mixed with the background; weight 1 is the colour itself."""
    return tuple(round(b + weight * (c - b)) for c, b in zip(colour, _BACKGROUND))


def _arrow_stations(vertices: NDArray[np.float64], spacing: float):
    """Points and unit tangents every `spacing` (same unit as vertices) along a closed polyline.

    Returns ((K, 2) points, (K, 2) tangents), K >= 1 for a curve of positive length.
    """
    closed = np.vstack([vertices, vertices[:1]])
    seg = np.diff(closed, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    total = float(seg_len.sum())
    if total <= 0.0:
        return np.zeros((0, 2)), np.zeros((0, 2))
    count = max(1, int(total // spacing))
    s = (np.arange(count) + 0.5) * (total / count)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    idx = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    frac = (s - cum[idx]) / np.where(seg_len[idx] > 0, seg_len[idx], 1.0)
    points = closed[idx] + frac[:, None] * seg[idx]
    tangents = seg[idx] / np.where(seg_len[idx] > 0, seg_len[idx], 1.0)[:, None]
    return points, tangents


class Renderer:
    """Draws `Snapshot`s of one arena; reuses its surfaces, so frames cost no new allocations
    beyond the returned array.

    Arguments:
        arena: (width, height) [m].
        curves: closed curves as (M, 2) vertex arrays [m]; travel direction = vertex order.
        robot_radius: body radius [m].
        mode: "human" (window) or "rgb_array" (returns frames, headless).
        fps: frame rate of the human window [1/s].
        width_px: image width [px]; the height follows the arena's aspect ratio.
    """

    def __init__(
        self,
        arena: tuple[float, float],
        curves: list[NDArray[np.float64]],
        robot_radius: float,
        mode: str,
        fps: int = 20,
        width_px: int = 800,
    ) -> None:
        if mode not in _MODES:
            raise ValueError(f"mode must be one of {_MODES}, got {mode!r}")
        arena_w, arena_h = (float(v) for v in arena)
        if not (arena_w > 0.0 and arena_h > 0.0):
            raise ValueError(f"arena must be (width, height) > 0 m, got {arena!r}")
        if not robot_radius > 0.0:
            raise ValueError(f"robot_radius must be > 0 m, got {robot_radius!r}")
        if not fps > 0:
            raise ValueError(f"fps must be > 0, got {fps!r}")
        if not width_px > 2 * _MARGIN_PX:
            raise ValueError(f"width_px must be > {2 * _MARGIN_PX}, got {width_px!r}")
        curves = [np.asarray(c, dtype=np.float64) for c in curves]
        for i, c in enumerate(curves):
            if c.ndim != 2 or c.shape[1] != 2 or len(c) < 2:
                raise ValueError(f"curves[{i}] must be (M >= 2, 2) vertices, got shape {c.shape}")

        self._pygame = pg = _import_pygame()
        self.mode = mode
        self.fps = int(fps)
        self._scale = (int(width_px) - 2 * _MARGIN_PX) / arena_w  # [px/m]
        self.width = int(width_px)
        self.height = round(arena_h * self._scale) + 2 * _MARGIN_PX
        self._robot_px = max(2, round(robot_radius * self._scale))
        self._trails: dict[int, deque] = {}
        self._last_time = -np.inf
        self._closed = False

        self._window = None
        self._clock = None
        if mode == "rgb_array":
            os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        else:
            pg.display.init()
            self._window = pg.display.set_mode((self.width, self.height))
            pg.display.set_caption("curve_env")
            self._clock = pg.time.Clock()
        self._canvas = pg.Surface((self.width, self.height), 0, 24, _RGB_MASKS)
        self._background = pg.Surface((self.width, self.height), 0, 24, _RGB_MASKS)
        self._font = self._load_font()
        self._draw_background(arena_w, arena_h, curves)

    # ------------------------------------------------------------ public
    def draw(self, snap: Snapshot) -> NDArray[np.uint8] | None:
        """Draw `snap`; returns a fresh (H, W, 3) uint8 frame in rgb_array mode, else None."""
        if self._closed:
            raise RuntimeError("Renderer.draw called after close()")
        pg = self._pygame
        canvas = self._canvas
        canvas.blit(self._background, (0, 0))

        centres = self._to_px(np.asarray(snap.position, dtype=np.float64))
        refused = np.zeros(len(snap.assigned), bool) if snap.refused is None else snap.refused
        colours = [_REFUSED if r and a < 0 else self._fill(int(a))
                   for a, r in zip(snap.assigned.tolist(), refused.tolist())]
        self._update_trails(snap, centres)
        self._draw_trails(snap, colours)
        self._draw_links(snap, centres)
        self._draw_robots(snap, centres, colours)
        self._draw_text(snap)

        if self.mode == "human":
            pg.event.pump()
            self._window.blit(canvas, (0, 0))
            pg.display.flip()
            self._clock.tick(self.fps)
            return None
        # the canvas's bytes are already R, G, B row-major: one memcpy, ~50x faster than surfarray
        rows = np.frombuffer(canvas.get_buffer(), dtype=np.uint8).reshape(self.height, -1)
        return rows[:, : 3 * self.width].reshape(self.height, self.width, 3).copy()

    def close(self) -> None:
        """Release the window, if any; safe to call more than once."""
        if self._closed:
            return
        self._closed = True
        self._trails.clear()
        if self._window is not None:
            self._pygame.display.quit()
            self._window = None

    # ------------------------------------------------------------ internals
    def _to_px(self, xy: NDArray[np.float64]) -> NDArray[np.int64]:
        """(n, 2) arena points [m] -> (n, 2) integer pixel coordinates (y down)."""
        px = np.empty((len(xy), 2), dtype=np.int64)
        px[:, 0] = np.rint(_MARGIN_PX + xy[:, 0] * self._scale)
        px[:, 1] = np.rint(self.height - _MARGIN_PX - xy[:, 1] * self._scale)
        return px

    def _fill(self, curve: int) -> tuple[int, int, int]:
        return _UNASSIGNED if curve < 0 else _CURVE_COLOURS[curve % len(_CURVE_COLOURS)]

    def _load_font(self):
        pg = self._pygame
        try:  # pygame builds without SDL_ttf raise NotImplementedError on use
            pg.font.init()
            return pg.font.Font(None, 20)
        except (NotImplementedError, OSError, RuntimeError, pg.error):
            return None

    def _draw_background(self, arena_w: float, arena_h: float, curves) -> None:
        pg = self._pygame
        bg = self._background
        bg.fill(_OUTSIDE)
        corner = self._to_px(np.array([[0.0, arena_h]]))[0]
        rect = pg.Rect(int(corner[0]), int(corner[1]),
                       round(arena_w * self._scale), round(arena_h * self._scale))
        pg.draw.rect(bg, _BACKGROUND, rect)
        pg.draw.rect(bg, _WALL, rect.inflate(_WALL_PX, _WALL_PX), width=_WALL_PX)
        for i, vertices in enumerate(curves):
            colour = self._fill(i)
            pts = self._to_px(vertices).tolist()
            pg.draw.aalines(bg, colour, True, pts)
            points, tangents = _arrow_stations(vertices * self._scale, _ARROW_SPACING_PX)
            for p, t in zip(self._to_px(points / self._scale), tangents):
                tx, ty = t[0], -t[1]  # y flips on screen
                nx, ny = -ty, tx
                tip = (p[0] + tx * _ARROW_SIZE_PX, p[1] + ty * _ARROW_SIZE_PX)
                half = 0.6 * _ARROW_SIZE_PX
                left = (p[0] - tx * _ARROW_SIZE_PX * 0.5 + nx * half,
                        p[1] - ty * _ARROW_SIZE_PX * 0.5 + ny * half)
                right = (p[0] - tx * _ARROW_SIZE_PX * 0.5 - nx * half,
                         p[1] - ty * _ARROW_SIZE_PX * 0.5 - ny * half)
                pg.draw.polygon(bg, colour, (tip, left, right))

    def _update_trails(self, snap: Snapshot, centres: NDArray[np.int64]) -> None:
        if snap.time < self._last_time:  # a new episode
            self._trails.clear()
        self._last_time = snap.time
        alive = set()
        for slot, xy in zip(snap.slots.tolist(), centres.tolist()):
            alive.add(slot)
            trail = self._trails.get(slot)
            if trail is None:
                trail = self._trails[slot] = deque(maxlen=TRAIL_LENGTH)
            trail.append(xy)
        for slot in [s for s in self._trails if s not in alive]:
            del self._trails[slot]

    def _draw_trails(self, snap: Snapshot, colours) -> None:
        pg = self._pygame
        for slot, colour in zip(snap.slots.tolist(), colours):
            trail = list(self._trails[slot])
            if len(trail) < 2:
                continue
            step = max(1, -(-(len(trail) - 1) // _TRAIL_CHUNKS))
            for start in range(0, len(trail) - 1, step):
                chunk = trail[start:start + step + 1]
                weight = 0.15 + 0.6 * (start + step) / (len(trail) - 1 + step)
                pg.draw.lines(self._canvas, _blend(colour, weight), False, chunk, 2)

    def _draw_links(self, snap: Snapshot, centres: NDArray[np.int64]) -> None:
        pg = self._pygame
        n = len(centres)
        for sender, receiver, kind in np.asarray(snap.links, dtype=np.int64).tolist():
            if not (0 <= sender < n and 0 <= receiver < n):
                continue
            pg.draw.line(self._canvas, _LINK_COLOURS.get(kind, _LINK_OTHER),
                         centres[sender].tolist(), centres[receiver].tolist(), 2)

    def _draw_robots(self, snap: Snapshot, centres: NDArray[np.int64], colours) -> None:
        pg = self._pygame
        r = self._robot_px
        heading = np.asarray(snap.heading, dtype=np.float64)
        tips = np.empty_like(centres)
        tips[:, 0] = np.rint(centres[:, 0] + r * np.cos(heading))
        tips[:, 1] = np.rint(centres[:, 1] - r * np.sin(heading))
        for c, tip, colour in zip(centres.tolist(), tips.tolist(), colours):
            pg.draw.circle(self._canvas, colour, c, r)
            pg.draw.circle(self._canvas, _OUTLINE, c, r, 1)
            pg.draw.line(self._canvas, _OUTLINE, c, tip, 2)

    def _draw_text(self, snap: Snapshot) -> None:
        if self._font is None:
            return
        n = len(snap.position)
        admitted = int(np.count_nonzero(np.asarray(snap.assigned) >= 0))
        text = (f"t = {snap.time:7.2f} s   robots {n}   admitted {admitted}   "
                f"messages {len(snap.links)}")
        self._canvas.blit(self._font.render(text, True, _TEXT), (_MARGIN_PX + 4, _MARGIN_PX + 2))
