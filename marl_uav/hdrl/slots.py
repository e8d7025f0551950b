"""Static index arrays from the schedule that the learner spreads per-period values over slots
and builds its targets with (no `ObsLayout`: the schedule says which slot decides which period)."""

from __future__ import annotations

from typing import Literal

import numpy as np
import torch

from marl_uav.sim.schedule import Schedule


class SlotIndex:
    """Static index arrays from the schedule: slot → period, slot active (at/after its period's
    decision), period → decision slot (0 for a period without one; it is never active), the
    slot's phase within its period, and the bootstrap slot of each target."""

    def __init__(self, schedule: Schedule, *, gamma: float, target: Literal["one_step", "period"]) -> None:
        n, p = schedule.num_slots, schedule.num_periods
        per = np.array([schedule.period_of(i) for i in range(n)])
        dec = np.array([schedule.decision_slot(j) if schedule.decision_slot(j) is not None else 0 for j in range(p)])
        decides = [schedule.decision_slot(per[i]) for i in range(n)]
        active = np.array([d is not None and i >= d for i, d in enumerate(decides)])
        self.period_N = torch.from_numpy(per).long()
        self.active_N = torch.from_numpy(active.astype(np.float32))
        self.decision_P = torch.from_numpy(dec).long()
        self.has_decision_P = torch.tensor([schedule.decision_slot(j) is not None for j in range(p)])
        self.is_decision_N = torch.from_numpy(schedule.is_decision_N.copy())
        phase = np.array([i - schedule.period_start(per[i]) for i in range(n)])
        self.phase_NS = torch.from_numpy((phase[:, None] == np.arange(schedule.n_sync)).astype(np.float32))
        self.num_slots, self.num_periods = n, p
        # Targets: slot n sums its rewards up to (excluding) nxt[n] and bootstraps there (none
        # when nxt[n] = N): one_step nxt = n + 1; period nxt = the next period's first slot.
        if target == "period":
            nxt = np.array([schedule.period_end(per[i]) + 1 for i in range(n)])
        else:
            nxt = np.arange(1, n + 1)
        self.boot_slots = np.unique(nxt[nxt < n])
        """The slots whose target Q' is needed (sorted)."""
        # Column of nxt[n] among boot_slots (any valid column where there is no bootstrap).
        col = np.minimum(np.searchsorted(self.boot_slots, nxt), max(len(self.boot_slots) - 1, 0))
        self.boot_col_N = torch.from_numpy(col).long()
        self.boot_weight_N = torch.from_numpy(np.where(nxt < n, gamma ** (nxt - np.arange(n)), 0.0).astype(np.float32))
        g = np.zeros((n, n), dtype=np.float32)
        for i in range(n):
            g[i, i : nxt[i]] = gamma ** np.arange(nxt[i] - i)
        self.reward_sum_NN = torch.from_numpy(g)
        """y's reward part: R = r @ G.T, G[n, i] = γ^(i−n) for n ≤ i < nxt[n]."""

    def spread(self, x_BP: torch.Tensor) -> torch.Tensor:
        """(B, P, ...) per-period values → (B, N, ...) per slot, zero before each decision."""
        out = x_BP[:, self.period_N]
        return out * self.active_N.view(1, -1, *([1] * (out.dim() - 2)))
