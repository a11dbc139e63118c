"""The reference policy over B arenas in one compiled call: every arena's protocol memory stacked.

`ArenaStates` holds `fastpath.ProtocolState`'s arrays with a leading arena axis (arena b's uids
are the slots of its own arena); `arenas_step` runs `fastpath.policy_step`, unchanged, on each
arena's alive rows with that arena's memory, so arena b acts exactly as a policy of its own
would. Used by `ReferencePolicy.act_arenas` for `curve_env.batched_env`.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from baselines import fastpath


class ArenaStates:
    """`fastpath.ProtocolState` of B arenas as (B, ...) arrays (a fresh memory is all zeros)."""

    def __init__(self, n_arenas: int, size: int, n_curves: int, capacity: int = 8) -> None:
        one = fastpath.ProtocolState(size, n_curves, capacity)
        self.names = tuple(vars(one))
        for name, value in vars(one).items():
            setattr(self, name, np.zeros((n_arenas,) + value.shape, dtype=value.dtype))

    def forget(self, arenas: NDArray[np.int64]) -> None:
        """Arenas start afresh (a new episode): their robots' memory is cleared."""
        for name in self.names:
            getattr(self, name)[arenas] = 0

    def grow(self, capacity: int) -> None:
        """Room for `capacity` entries per list in every arena (`ProtocolState.grow`)."""
        for name in self.names:
            value = getattr(self, name)
            if name not in ("ints", "times", "refused") and capacity > value.shape[2]:
                pad = [(0, 0), (0, 0), (0, capacity - value.shape[2])] + [(0, 0)] * (value.ndim - 3)
                setattr(self, name, np.pad(value, pad))

    @property
    def capacity(self) -> int:
        return int(self.outbox.shape[2])


@numba.njit(cache=True)
def arenas_step(obs, alive, now, start_arena, start_row, off, icfg, fcfg, bins, curve_info,
                preview_arc, capacity, ints, times, refused, outbox, passed, passed_t, offc,
                offc_t, res, mode, target, msg, out):  # pragma: no cover
    """`fastpath.policy_step` for the alive rows (slot order) of each arena b >= start_arena
    of obs (B, S, D), at times now (B,) [s], with arena b's memory (`ArenaStates` arrays) and
    scratch mode, target (B, S), msg (B, S, 6); writes the actions into out (B, S, 9).
    Returns (-1, -1) when done, or (b, row): arena b's row could overflow a list (nothing of
    it changed: grow and call again from (b, row)), or row -2, a uid outside the memory."""
    n_arenas, n_slots, d = obs.shape
    no_uids = np.empty(0, dtype=np.int64)
    slots = np.empty(n_slots, dtype=np.int64)
    alive_obs = np.empty((n_slots, d), dtype=obs.dtype)
    for b in range(start_arena, n_arenas):
        n = 0
        for s in range(n_slots):
            if alive[b, s]:
                slots[n] = s
                for f in range(d):  # element copies: a row slice per row costs more
                    alive_obs[n, f] = obs[b, s, f]
                n += 1
        if n == 0:
            continue
        row, actions = fastpath.policy_step(
            alive_obs[:n], no_uids, now[b], start_row if b == start_arena else 0, off, icfg, fcfg,
            bins, curve_info, preview_arc, capacity, ints[b], times[b], refused[b], outbox[b],
            passed[b], passed_t[b], offc[b], offc_t[b], res[b], mode[b, :n], target[b, :n],
            msg[b, :n])
        if row != -1:
            return b, row
        for i in range(n):
            for f in range(actions.shape[1]):
                out[b, slots[i], f] = actions[i, f]
    return -1, -1
