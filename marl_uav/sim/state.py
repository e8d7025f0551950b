"""The mutable state of B episodes stepped in lockstep (all at the same slot)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(eq=False)
class BatchState:
    slot: int
    """The current slot n (0-based); == N once the mission is over."""
    q_B2: np.ndarray
    """UAV position in the current slot (m)."""
    traj_BN2: np.ndarray
    """Positions flown so far; rows after `slot` are not yet defined (zeros)."""
    samples_BPK: np.ndarray
    """Sample index each GD sees in each period (drawn at reset)."""
    selected_BK: np.ndarray
    """ξ of the current period (bool); zeros before its decision slot."""
    ratio_idx_BK: np.ndarray
    """Index into Ω of each GD's ratio this period (0 when not selected)."""
    delivered_BK: np.ndarray
    """Bits deliverable so far in the current window, per GD (the channel capacity used)."""
    seeds: tuple[int, ...]
    shadow_db_BNK: np.ndarray | None = None
    """Per-slot shadowing of each GD's link (dB, drawn at reset); None = no shadowing."""
    decided_slot: int = -1
    """The slot whose decision `decide` last set (a second `decide` in one slot is refused)."""
    plan_outlook_BPC: np.ndarray | None = None
    """The outlook columns (B, P, 2K) of the flight plan each episode's UAV declared
    (`observe.declare_plan`); None: none declared."""

    @property
    def batch(self) -> int:
        return int(self.q_B2.shape[0])

    def copy(self) -> BatchState:
        return BatchState(
            slot=self.slot,
            q_B2=self.q_B2.copy(),
            traj_BN2=self.traj_BN2.copy(),
            samples_BPK=self.samples_BPK.copy(),
            selected_BK=self.selected_BK.copy(),
            ratio_idx_BK=self.ratio_idx_BK.copy(),
            delivered_BK=self.delivered_BK.copy(),
            seeds=self.seeds,
            shadow_db_BNK=None if self.shadow_db_BNK is None else self.shadow_db_BNK.copy(),
            decided_slot=self.decided_slot,
            plan_outlook_BPC=None if self.plan_outlook_BPC is None else self.plan_outlook_BPC.copy(),
        )
