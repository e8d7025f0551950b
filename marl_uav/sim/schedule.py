"""The acting schedule: who acts at slot n, in what order, and which slots form each period.

Slots are 0-based here (slot n = the paper's n+1). Period l starts (GDs sense) at
m = l·N_sync; the offloading decision is taken at m + N_local and held to the period's end;
the upload uses the rates of slots m + N_local … end; the period ends at
min(m + N_sync − 1, N − 1) (the last period may be cut short by the mission end, and then has
no decision if its decision slot falls after the mission).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

UAV = "uav"
ROUTER = "router"


def expert_name(k: int) -> str:
    return f"expert_{k}"


@dataclass(frozen=True)
class Schedule:
    num_slots: int
    n_sync: int
    n_local: int
    num_gds: int

    @property
    def num_periods(self) -> int:
        return (self.num_slots - 1) // self.n_sync + 1

    def period_of(self, slot: int) -> int:
        return min(slot, self.num_slots - 1) // self.n_sync

    def period_start(self, period: int) -> int:
        return period * self.n_sync

    def period_end(self, period: int) -> int:
        return min(period * self.n_sync + self.n_sync - 1, self.num_slots - 1)

    def decision_slot(self, period: int) -> int | None:
        s = period * self.n_sync + self.n_local
        return s if s <= self.period_end(period) else None

    @cached_property
    def is_decision_N(self) -> np.ndarray:
        out = np.zeros(self.num_slots, dtype=bool)
        for p in range(self.num_periods):
            d = self.decision_slot(p)
            if d is not None:
                out[d] = True
        return out

    @cached_property
    def is_period_end_N(self) -> np.ndarray:
        out = np.zeros(self.num_slots, dtype=bool)
        for p in range(self.num_periods):
            out[self.period_end(p)] = True
        return out

    @cached_property
    def in_window_N(self) -> np.ndarray:
        """Slots whose rate counts toward the current period's upload."""
        out = np.zeros(self.num_slots, dtype=bool)
        for p in range(self.num_periods):
            d = self.decision_slot(p)
            if d is not None:
                out[d : self.period_end(p) + 1] = True
        return out

    def window_slots(self, period: int) -> range:
        d = self.decision_slot(period)
        return range(0) if d is None else range(d, self.period_end(period) + 1)

    def is_decision(self, slot: int) -> bool:
        return bool(0 <= slot < self.num_slots and self.is_decision_N[slot])

    def turn_order(self, slot: int, selected_K: np.ndarray | None = None) -> list[str]:
        """Agents acting at `slot`: router, then the selected GDs' experts in index order, then uav.

        At a decision slot the experts are known only after the router acted; pass the router's
        selection as `selected_K` to get them (without it, the list stops after the router)."""
        if not self.is_decision(slot):
            return [UAV]
        if selected_K is None:
            return [ROUTER]
        return [ROUTER, *(expert_name(int(k)) for k in np.flatnonzero(selected_K)), UAV]
