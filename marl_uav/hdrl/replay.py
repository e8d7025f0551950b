"""FIFO replay of whole episodes (paper §IV-C: capacity |D| = 1000 episodes, FIFO).

One record type, `Episodes`, spells the fields once, each with its shape in its name (B
episodes, N slots, P periods, K GDs, W ratios, D / U / C the observation widths): the
collector's `EpisodeBatch` (numpy) and the learner's `ReplayBatch` (torch, what
`EpisodeReplay.sample` returns) are the same dataclass over the two array types. Per slot it
holds the observations, the executed heading and the two reward terms kept apart (r_inf and the
deviation in km²), so the Lagrangian mode recomputes r = r_inf − λ·dev with the *current* λ at
update time; per period the decision's relaxed vectors ẑ_ξ, ẑ_ω and the hard ξ (zeros for a
period without decision). The buffer is float32, allocated at the first episode stored (its
widths are the episodes'); `state_dict` / `load_state_dict` round-trip it exactly as torch
tensors (checkpoints load with `weights_only=True`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import numpy as np
import torch

A = TypeVar("A", np.ndarray, torch.Tensor)


@dataclass(frozen=True, eq=False)
class Episodes(Generic[A]):
    """B whole episodes (numpy: `EpisodeBatch`, torch: `ReplayBatch`)."""

    obs_BND: A
    """Global observation o[n]."""
    uav_obs_BNU: A
    """UAV observation o[n] ⊕ ξ ⊕ ω."""
    theta_BN: A
    """Heading sent to the sim (after noise and clip)."""
    r_inf_BN: A
    """Inference reward −Σ_k CE_k at a period's last slot, else 0."""
    r_local_BN: A
    """−Σ_k CE_k of the local answers at a period's last slot, else 0: the baseline our update
    path subtracts (it depends on no decision)."""
    dev_km2_BN: A
    """‖q[n] − q_ref[n]‖² in km²."""
    zxi_BPK: A
    """Relaxed ẑ_ξ of each period's decision."""
    zom_BPKW: A
    """Relaxed ẑ_ω (every GD; the learner masks by ξ)."""
    xi_BPK: A
    """Hard ξ (0/1)."""
    critic_obs_BNC: A | None = None
    """The critic's observation when it differs from `obs_BND` (`train.critic_input = state`)."""
    fingerprint_B1: A | None = None
    """Training progress e / 5000 when the episode was collected (our update path's critic
    fingerprint; the trainer sets it, `trainer.fingerprint_of`)."""

    @property
    def size(self) -> int:
        return int(self.theta_BN.shape[0])

    def head(self, count: int) -> Episodes[A]:
        """The first `count` episodes."""
        return dataclasses.replace(self, **{name: v[:count] for name, v in self.arrays().items()})

    def arrays(self) -> dict[str, A]:
        """name → array, for the fields this batch holds (None fields left out)."""
        return {f.name: v for f in dataclasses.fields(self) if (v := getattr(self, f.name)) is not None}


EpisodeBatch = Episodes[np.ndarray]
"""Episodes as the collector records them (numpy float32)."""
ReplayBatch = Episodes[torch.Tensor]
"""Episodes as the learner updates on them (torch float32; `EpisodeReplay.sample`)."""


def field_shape(name: str, sizes: Mapping[str, int]) -> tuple[int, ...] | None:
    """The shape of the `Episodes` field `name`, read from the letters of its name (`zom_BPKW` →
    (B, P, K, W) from `sizes`); None where `sizes` lacks one of them (a field not recorded)."""
    letters = name.rsplit("_", 1)[1]
    return tuple(sizes[c] for c in letters) if all(c in sizes for c in letters) else None


def legacy_name(name: str) -> str:
    """A field's name before the shapes joined the names (`obs_BND` → `obs`): older checkpoints'."""
    return name.rsplit("_", 1)[0]


class EpisodeReplay:
    """Ring buffer of whole episodes; the oldest is overwritten first."""

    def __init__(self, capacity: int) -> None:
        self.capacity = int(capacity)
        self.data: dict[str, np.ndarray] = {}
        self.ptr = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def _allocate(self, rows: dict[str, np.ndarray]) -> None:
        self.data = {name: np.zeros((self.capacity, *a.shape[1:]), dtype=np.float32) for name, a in rows.items()}

    def add(self, batch: EpisodeBatch) -> None:
        arrays = batch.arrays()
        if not self.data:
            self._allocate(arrays)
        if set(arrays) != set(self.data):
            raise ValueError(f"replay: episodes with fields {sorted(arrays)}, the buffer holds {sorted(self.data)}")
        for i in range(batch.size):
            for name, arr in self.data.items():
                arr[self.ptr] = arrays[name][i]
            self.ptr = (self.ptr + 1) % self.capacity
            self.size = min(self.size + 1, self.capacity)

    def sample_indices(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """`count` distinct episodes, uniformly (without replacement when the buffer allows)."""
        replace = count > self.size
        return np.sort(rng.choice(self.size, size=count, replace=replace))

    def get(self, idx: np.ndarray) -> ReplayBatch:
        """The episodes at `idx` as torch tensors."""
        return ReplayBatch(**{name: torch.from_numpy(arr[idx]) for name, arr in self.data.items()})

    def sample(self, count: int, rng: np.random.Generator) -> ReplayBatch:
        """A mini-batch of `count` episodes (`sample_indices`, then `get`)."""
        return self.get(self.sample_indices(count, rng))

    # -- checkpointing ------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        n = self.size
        return {
            "ptr": self.ptr,
            "size": n,
            "capacity": self.capacity,
            "data": {name: torch.from_numpy(arr[:n].copy()) for name, arr in self.data.items()},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if int(state["capacity"]) != self.capacity:
            raise ValueError(f"replay capacity {state['capacity']} in the checkpoint, {self.capacity} configured")
        n = int(state["size"])
        data = state["data"]
        assert isinstance(data, dict)
        names = {f.name for f in dataclasses.fields(Episodes)}
        by_legacy = {legacy_name(f): f for f in names}
        rows = {name if name in names else by_legacy[name]: t.numpy() for name, t in data.items()}
        self._allocate(rows)
        for name, arr in self.data.items():
            arr[:n] = rows[name]
        self.ptr = int(state["ptr"])
        self.size = n
