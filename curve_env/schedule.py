"""The schedule of joins and leaves: the plan a config fixes, and one arena's run through it.

`SchedulePlan` is what `EnvConfig.schedule` means for every episode (when each event fires, the
slots of its joiners, the slots removed by name); `ScheduleRun` is one episode's progress through
it (the next event, the named removals still to come, the joiners still waiting for a clear
pose). `CurveTrackingEnv` runs one, `BatchedCurveEnv` one per arena; the semantics are those of
`curve_env.config.ScheduleEvent`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from curve_env.config import EnvConfig

NO_SLOTS = np.zeros(0, dtype=np.int64)
NO_SLOTS.setflags(write=False)


@dataclass(frozen=True)
class SchedulePlan:
    """The config's schedule as control steps and slots."""

    fire: tuple[int, ...]
    """control step at which each event fires (max_cycles + 1: never)"""
    join_base: tuple[int, ...]
    """slot of each event's first joiner; the last entry is add_robots' first slot"""
    add: tuple[int, ...]
    """robots each event adds"""
    remove_count: tuple[int, ...]
    """random leavers of each event (0 for a removal by name)"""
    remove_slots: tuple[tuple[int, ...] | None, ...]
    """slots each event removes by name (None: a random removal or none)"""
    named_at: dict[int, int]
    """slot -> index of the event (one that fires) that removes it by name"""

    @classmethod
    def for_config(cls, cfg: EnvConfig) -> SchedulePlan:
        never = cfg.max_cycles + 1
        fire = tuple(cfg.fire_step(e.t) or never for e in cfg.schedule)
        slot_of = {f"robot_{i}": i for i in range(cfg.max_robots)}
        named = tuple(tuple(slot_of[n] for n in e.remove) if isinstance(e.remove, tuple) else None
                      for e in cfg.schedule)
        return cls(
            fire=fire,
            join_base=tuple(np.cumsum([cfg.n_robots] + [e.add for e in cfg.schedule]).tolist()),
            add=tuple(e.add for e in cfg.schedule),
            remove_count=tuple(0 if isinstance(e.remove, tuple) else int(e.remove)
                               for e in cfg.schedule),
            remove_slots=named,
            named_at={s: i for i, ns in enumerate(named) if ns is not None and fire[i] < never
                      for s in ns},
        )


class ScheduleRun:
    """One episode's progress through a `SchedulePlan`."""

    def __init__(self, plan: SchedulePlan) -> None:
        self.plan = plan
        self.event_i = 0
        """the next event"""
        self.reserved = dict(plan.named_at)
        """slots a not yet fired event removes by name -> that event"""
        self.waiting: list[int] = []
        """scheduled joiners' slots still without a clear pose, in order"""

    def pending(self, cycle: int) -> bool:
        """Something is due at control step `cycle`: a waiting joiner or an event."""
        plan = self.plan
        return bool(self.waiting) or (self.event_i < len(plan.fire)
                                      and plan.fire[self.event_i] <= cycle)

    def place_waiting(self, place: Callable[[NDArray[np.int64]], int]) -> None:
        """Admit the waiting joiners, in order, as far as `place(slots) -> how many it placed`
        (the first ones) finds clear poses."""
        placed = place(np.asarray(self.waiting, dtype=np.int64))
        del self.waiting[:placed]

    def apply(self, cycle: int, rng: np.random.Generator, alive: Callable[[], NDArray[np.int64]],
              place: Callable[[NDArray[np.int64]], int]) -> NDArray[np.int64]:
        """Run the events due at control step `cycle`: admit joiners through `place`, return
        the slots of the leavers (ascending; still in the world). `alive()` gives the slots in
        the world now; random leavers are drawn from `rng`."""
        if self.waiting:
            self.place_waiting(place)
        plan = self.plan
        leaving: list[int] = []
        while self.event_i < len(plan.fire) and plan.fire[self.event_i] <= cycle:
            i = self.event_i
            self.event_i += 1
            named = plan.remove_slots[i]
            if named is not None:
                for slot in named:
                    del self.reserved[slot]
                    if slot in self.waiting:
                        self.waiting.remove(slot)  # never placed: its join is cancelled
                    else:
                        leaving.append(slot)
            elif plan.remove_count[i]:
                gone = set(leaving)
                candidates = [s for s in alive().tolist()
                              if s not in gone and s not in self.reserved]
                k = min(plan.remove_count[i], len(candidates))
                leaving += [int(s) for s in rng.choice(candidates, size=k, replace=False)]
            if plan.add[i]:
                self.waiting.extend(range(plan.join_base[i], plan.join_base[i + 1]))
                self.place_waiting(place)
        return np.asarray(sorted(leaving), dtype=np.int64) if leaving else NO_SLOTS
