"""FIFO replay of whole episodes (paper §IV-C: capacity |D| = 1000 episodes, FIFO).

Each episode is stored as fixed-shape arrays (N slots, P periods): per slot the observations,
the executed heading and the two reward terms kept apart (r_inf and the deviation in km²), so
the Lagrangian mode recomputes r = r_inf − λ·dev with the *current* λ at update time; per period
the decision's relaxed vectors ẑ_ξ, ẑ_ω and the hard ξ (zeros for a period without decision).
Storage is preallocated float32; `state_dict` / `load_state_dict` round-trip it exactly as
torch tensors (checkpoints load with `weights_only=True`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

FIELDS = ("obs", "uav_obs", "critic_obs", "theta", "r_inf", "r_local", "dev_km2", "zxi", "zom", "xi", "fingerprint")


@dataclass(frozen=True, eq=False)
class EpisodeBatch:
    """B whole episodes. Shapes: N slots, P periods, D/U/C obs dims, K GDs, W ratios."""

    obs: np.ndarray
    """(B, N, D) global observation o[n]."""
    uav_obs: np.ndarray
    """(B, N, U) UAV observation o[n] ⊕ ξ ⊕ ω."""
    critic_obs: np.ndarray | None
    """(B, N, C) the critic's observation when it differs from `obs` (critic_input = state)."""
    theta: np.ndarray
    """(B, N) heading sent to the sim (after noise and clip)."""
    r_inf: np.ndarray
    """(B, N) inference reward −Σ_k CE_k at a period's last slot, else 0."""
    r_local: np.ndarray
    """(B, N) −Σ_k CE_k of the local answers at a period's last slot, else 0: the baseline
    `train.reward_baseline = local` subtracts (it depends on no decision)."""
    dev_km2: np.ndarray
    """(B, N) ‖q[n] − q_ref[n]‖² in km²."""
    zxi: np.ndarray
    """(B, P, K) relaxed ẑ_ξ of each period's decision."""
    zom: np.ndarray
    """(B, P, K, W) relaxed ẑ_ω (every GD; the learner masks by ξ)."""
    xi: np.ndarray
    """(B, P, K) hard ξ (0/1)."""
    fingerprint: np.ndarray | None = None
    """(B, 1) training progress e / 5000 when the episode was collected (`train.
    critic_fingerprint`; the trainer sets it, `trainer.fingerprint_of`)."""

    @property
    def size(self) -> int:
        return int(self.theta.shape[0])


class EpisodeReplay:
    """Ring buffer of whole episodes; the oldest is overwritten first."""

    def __init__(self, capacity: int, shapes: dict[str, tuple[int, ...]]) -> None:
        self.capacity = int(capacity)
        self.shapes = dict(shapes)
        self.data = {name: np.zeros((self.capacity, *shape), dtype=np.float32) for name, shape in self.shapes.items()}
        self.ptr = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, batch: EpisodeBatch) -> None:
        for i in range(batch.size):
            for name in self.shapes:
                self.data[name][self.ptr] = getattr(batch, name)[i]
            self.ptr = (self.ptr + 1) % self.capacity
            self.size = min(self.size + 1, self.capacity)

    def sample_indices(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """`count` distinct episodes, uniformly (without replacement when the buffer allows)."""
        replace = count > self.size
        return np.sort(rng.choice(self.size, size=count, replace=replace))

    def get(self, idx: np.ndarray) -> dict[str, torch.Tensor]:
        return {name: torch.from_numpy(arr[idx]) for name, arr in self.data.items()}

    # -- checkpointing ------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, object]:
        n = self.size
        return {
            "ptr": self.ptr,
            "size": n,
            "capacity": self.capacity,
            "data": {name: torch.from_numpy(arr[:n].copy()) for name, arr in self.data.items()},
        }

    def load_state_dict(self, state: dict[str, object]) -> None:
        if int(state["capacity"]) != self.capacity:  # type: ignore[call-overload]
            raise ValueError(f"replay capacity {state['capacity']} in the checkpoint, {self.capacity} configured")
        n = int(state["size"])  # type: ignore[call-overload]
        data = state["data"]
        assert isinstance(data, dict)
        for name, arr in self.data.items():
            arr[:] = 0
            arr[:n] = data[name].numpy()
        self.ptr = int(state["ptr"])  # type: ignore[call-overload]
        self.size = n
