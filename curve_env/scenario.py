"""The task hook: what a scenario decides, apart from the env's API and step pipeline.

A task owns where robots appear (`spawn`), the curves and their capacities (`tasks`), the
observation layout and the observation rows built from the step's measurements (`observe`),
the reward terms and their weights (`reward`) and whether the message bus referees admissions
(`referee`). `CurveTrackingEnv` runs the pipeline (decode actions -> physics -> measure ->
communicate -> observe -> reward) and asks its task at those points; the config key `task`
names the class (default `CurveTask`, the paper's task). A new scenario is one subclass in one
file, overriding what it changes, e.g.

    class CornerStart(CurveTask):
        '''Robots start packed in the lower left corner.'''

        def spawn(self, rng, placed, k):
            return super().spawn(rng, placed, k, region=((0.0, 0.0), (0.6, 0.5)))

    env = curve_env.parallel_env(task=CornerStart)

with new reward terms registered by `curve_env.rewards.term` and weighed by name in `reward`.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from curve_env import observations, rewards
from curve_env.config import SPAWN_PAD, EnvConfig
from curve_env.spaces import ObsLayout
from curve_env.tasks import Tasks, load_tasks

SPAWN_CLEARANCE = 2 * SPAWN_PAD
"""free space between spawned robots and any other robot [m] (the fit check's padding)"""
SPAWN_ROUNDS = 200
"""rounds of 64 random candidate poses a spawn tries at least (plus 2 per robot placed)"""


class CurveTask:
    """The paper's task: n robots reach one of the config's closed curves, move along it at the
    desired speed keeping the spacing u_d, admitted through messages; a curve of length L takes
    N = L / u_d robots (`curve_env.tasks`). Robots appear at uniformly random clear positions
    with uniformly random headings (holonomic: 0)."""

    def __init__(self, cfg: EnvConfig) -> None:
        self.cfg = cfg
        self.tasks: Tasks = load_tasks(cfg.curves, cfg)
        """the curves, their lengths [m], capacities N and spacings u_d [m]"""
        self.layout = ObsLayout.for_config(cfg, self.tasks)
        """the observation row's fields and bounds"""
        self.referee = cfg.referee
        """the bus keeps every curve at or below its capacity (overrides counted)"""
        self._low = self.layout.low.astype(np.float64)
        self._high = self.layout.high.astype(np.float64)

    # ------------------------------------------------------------------ spawning
    def spawn(self, rng: np.random.Generator, placed: NDArray[np.float64], k: int,
              region: tuple[tuple[float, float], tuple[float, float]] | None = None
              ) -> NDArray[np.float64]:
        """Up to k random positions (m, 2) [m], m <= k, clear of the robots at `placed` (p, 2)
        [m] and of each other by SPAWN_CLEARANCE and SPAWN_PAD from the walls, drawn from
        `rng`; fewer only if the search (SPAWN_ROUNDS + 2 k rounds of 64 candidates) finds no
        more. `region` ((x0, y0), (x1, y1)) [m] limits the candidates (default: the arena)."""
        if k == 0:
            return np.zeros((0, 2))
        r = self.cfg.robot.radius
        (x0, y0), (x1, y1) = region if region is not None else ((0.0, 0.0), self.cfg.arena)
        lo = (max(x0, 0.0) + r + SPAWN_PAD, max(y0, 0.0) + r + SPAWN_PAD)
        hi = (min(x1, self.cfg.arena[0]) - r - SPAWN_PAD, min(y1, self.cfg.arena[1]) - r - SPAWN_PAD)
        if not (lo[0] < hi[0] and lo[1] < hi[1]):
            raise ValueError(f"spawn region {region!r} m leaves no room for a robot in the arena")
        min_d = 2 * r + SPAWN_CLEARANCE
        placed = np.ascontiguousarray(placed, dtype=np.float64).reshape(-1, 2)
        new = np.empty((k, 2))
        m = 0
        for _ in range(SPAWN_ROUNDS + 2 * k):
            m = _take_clear(rng.uniform(lo, hi, size=(64, 2)), placed, new, m, min_d)
            if m == k:
                return new
        return new[:m]

    def headings(self, rng: np.random.Generator, k: int) -> NDArray[np.float64]:
        """Headings (k,) [rad] of k robots appearing: uniform in [-pi, pi), holonomic 0 (the
        draw is made either way, so both actuations consume the generator alike)."""
        drawn = rng.uniform(-np.pi, np.pi, size=k)
        return np.zeros(k) if self.cfg.actuation == "holonomic" else drawn

    # --------------------------------------------------------------- observe, reward
    def observe(self, inp: observations.ObsInputs) -> NDArray[np.float32]:
        """Observation rows (n, D) float32 from the step's measurements (`obs_mode` applied:
        raw rows, or normalised into [-1, 1] for "normalized"), a new array each call (the
        batched env hands it out without copying)."""
        return self.shaped(observations.build_rows(inp, self.layout, self._low, self._high))

    def shaped(self, obs: NDArray[np.float32]) -> NDArray[np.float32]:
        """Raw observation rows (n, D) as `observe` returns them (`obs_mode` applied)."""
        return self.layout.normalize(obs) if self.cfg.obs_mode == "normalized" else obs

    def builtin_rows(self) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                    NDArray[np.float64]] | None:
        """(low, high, weights) if `observe` and `reward` are this class's own and the reward
        weighs built-in terms only: the layout's bounds as float64 (D,) and the built-in
        weights (`rewards.builtin_only`), what the pipeline's fused call needs to make the
        rows `observations.build_rows` and `rewards.compute` make (then `shaped`); else None."""
        cls = type(self)
        weights = rewards.builtin_only(self.cfg.reward)
        if cls.observe is not CurveTask.observe or cls.reward is not CurveTask.reward \
                or weights is None:
            return None
        return self._low, self._high, weights

    def reward(self, x: rewards.RewardInputs) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Total (n,) and unweighted terms (T, n), in the order of `reward_terms`."""
        return rewards.compute(self.cfg.reward, x)

    @property
    def reward_terms(self) -> tuple[str, ...]:
        """The terms this task weighs and the env reports as `reward_<term>`."""
        return tuple(self.cfg.reward)


@numba.njit(cache=True)
def _take_clear(cand, placed, new, m, min_d):  # pragma: no cover
    """Append to `new[:m]` (k, 2) [m], in order, each candidate of `cand` (c, 2) [m] at least
    `min_d` [m] from every robot at `placed` (p, 2) [m] and from the ones taken before, until
    `new` is full; returns how many `new` holds. Distances are libm's hypot, as np.hypot."""
    k = new.shape[0]
    for c in range(cand.shape[0]):
        x, y = cand[c, 0], cand[c, 1]
        if not (_nearest(x, y, placed, placed.shape[0]) >= min_d
                and _nearest(x, y, new, m) >= min_d):
            continue
        new[m, 0], new[m, 1] = x, y
        m += 1
        if m == k:
            break
    return m


@numba.njit(cache=True)
def _nearest(x, y, points, n):  # pragma: no cover
    """The distance [m] from (x, y) to the nearest of `points[:n]` (inf for none), libm's
    hypot of the differences."""
    nearest = math.inf
    for j in range(n):
        nearest = min(nearest, math.hypot(x - points[j, 0], y - points[j, 1]))
    return nearest
