"""The physics of one arena as a config builds it, and of B arenas behind one small interface.

`make_world(cfg)` is the one place a config becomes a physics world (`CurveTrackingEnv.reset`
and `WorldStack` both call it), `make_stack(cfg, B)` the one place it becomes B arenas'
physics (the batched env's). A stack is what the batched env asks of its physics: add and
remove robots by (arena, slot), step every arena with the commands of its live robots, and
read the live robots of every arena as one `pipeline.Measured`. `WorldStack` steps B `World`
objects in a loop (pymunk); `disc_world.DiscStack` steps all arenas in one compiled call.
`add_robots` hands robots to a world's or a stack's `add` in chunks.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from curve_env.config import EnvConfig
from curve_env.disc_world import DiscStack, DiscWorld
from curve_env.physics import World
from curve_env.pipeline import Measured

ADD_CHUNK = 256
"""robots handed to a world's `add` per call (its overlap check is O(k * n) in memory)"""


def make_world(cfg: EnvConfig) -> World | DiscWorld:
    """An empty arena of `cfg` (its robot, arena [m], control period [s], substeps, actuation)
    on the backend `cfg.physics` names: pymunk's `World` or the rigid-disc `DiscWorld`."""
    backend = World if cfg.physics == "pymunk" else DiscWorld
    return backend(cfg.robot, n_slots=max(cfg.max_robots, 1), arena=cfg.arena,
                   control_dt=cfg.control_dt, substeps=cfg.substeps, actuation=cfg.actuation)


def make_stack(cfg: EnvConfig, n_arenas: int) -> WorldStack | DiscStack:
    """B = `n_arenas` empty arenas of `cfg` on the backend `cfg.physics` names: B pymunk worlds
    (`WorldStack`) or one `DiscStack`."""
    if cfg.physics == "pymunk":
        return WorldStack(cfg, n_arenas)
    return DiscStack(cfg.robot, n_arenas=n_arenas, n_slots=max(cfg.max_robots, 1),
                     arena=cfg.arena, control_dt=cfg.control_dt, substeps=cfg.substeps,
                     actuation=cfg.actuation)


def add_robots(add: Callable[[NDArray, NDArray, NDArray], None], slots: NDArray[np.int64],
               positions: NDArray, headings: NDArray) -> None:
    """`add(slots, positions, headings)` (a world's `add`, or a stack's for one arena) over
    chunks of at most `ADD_CHUNK` of the robots `slots` (k,), `positions` (k, 2) [m],
    `headings` (k,) [rad]."""
    for i in range(0, slots.size, ADD_CHUNK):
        add(slots[i:i + ADD_CHUNK], positions[i:i + ADD_CHUNK], headings[i:i + ADD_CHUNK])


class WorldStack:
    """B arenas' physics; arena b holds slots 0 .. S-1."""

    def __init__(self, cfg: EnvConfig, n_arenas: int) -> None:
        self.cfg = cfg
        self.n_arenas = int(n_arenas)
        self.worlds: list[World | None] = [None] * self.n_arenas
        self._all = np.arange(self.n_arenas, dtype=np.int64)

    def restart(self, b: int) -> None:
        """Arena b empty again (a fresh world)."""
        if self.worlds[b] is not None:
            self.worlds[b].close()
        self.worlds[b] = make_world(self.cfg)

    def slots(self, b: int) -> NDArray[np.int64]:
        """(n,) the occupied slots of arena b, ascending."""
        return self.worlds[b].slots

    def positions(self, b: int) -> NDArray[np.float64]:
        """(n, 2) [m] the positions of arena b's robots, slot order."""
        return self.worlds[b].live().position

    def add(self, b: int, slots: NDArray[np.int64], positions: NDArray, headings: NDArray) -> None:
        """Robots into arena b's empty `slots` (k,) at `positions` (k, 2) [m], `headings` (k,)
        [rad], at rest."""
        self.worlds[b].add(slots, positions, headings)

    def add_many(self, arenas: NDArray[np.int64], slots: NDArray[np.int64],
                 positions: NDArray, headings: NDArray) -> bool:
        """No batched add (pymunk worlds take robots one arena at a time): returns False, so
        the caller adds arena by arena (`DiscStack.add_many`'s contract)."""
        return False

    def remove(self, b: int, slots: NDArray[np.int64]) -> None:
        """Take the robots of arena b's `slots` out."""
        self.worlds[b].remove(slots)

    def remove_many(self, arenas: NDArray[np.int64], slots: NDArray[np.int64]) -> None:
        """`remove` of arena arenas[i]'s slot slots[i] (an arena's slots in one run, arenas
        ascending), arena by arena."""
        for b in np.unique(arenas).tolist():
            self.remove(b, slots[arenas == b])

    def step(self, commands: NDArray[np.float64]) -> None:
        """Step every arena one control period with `commands` (n, 2) (`robot.drive_commands`)
        for the live robots, arena-major, slot order within an arena."""
        start = 0
        for world in self.worlds:
            end = start + world.slots.size
            world.step_live(commands[start:end])
            start = end

    def live(self, arenas: NDArray[np.int64] | None = None) -> Measured:
        """The live robots of `arenas` (ascending; default all) as pipeline rows."""
        arenas = self._all if arenas is None else np.asarray(arenas, dtype=np.int64)
        return Measured.of(arenas, [self.worlds[b].live() for b in arenas.tolist()])

    def close(self) -> None:
        for w in self.worlds:
            if w is not None:
                w.close()
        self.worlds = [None] * self.n_arenas
