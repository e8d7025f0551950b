"""The HDRL-MoE acting networks (paper §IV): UAV actor, gating network, K grouped experts, the
HDRL monolithic inference network, and their float32 numpy copies for collecting. (The critics
are the learner's: `marl_uav.hdrl.critics`; a run's networks together: `agents.policy`.)

Shapes: B batch, K GDs, W = |Ω| ratios (including 0), D observation dim.

Pure torch modules: no simulator, no RNG of their own (initialisation uses torch's global
generator, which `marl_uav.training.build` seeds through `torch.random.fork_rng`). The K experts are one
grouped module (batched `einsum` over K), not a Python loop, so K = 64 costs one matmul per
layer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Union

import numpy as np
import torch
from torch import nn

from agents.equivariant import EquivariantMoE, NumpyEquivariantMoE
from agents.mlp import NumpyMLP, mlp


@dataclass(frozen=True, eq=False)
class ReferenceFrame:
    """What a residual UAV actor knows of its duty: the reference checkpoints and how o[n]
    encodes the slot and the position, so it can read q[n] and q_ref[n+1] off its observation.
    o[n] = (n/N, (q − centre)/half, …) (`marl_uav.sim.observe`)."""

    reference_N2: np.ndarray
    """(N, 2) reference checkpoints q_ref (m)."""
    center_2: np.ndarray
    half_2: np.ndarray

    def offsets_np(self, obs_BD: np.ndarray, ahead: int) -> np.ndarray:
        """(B, 2) q_ref[n + ahead] − q[n] (m), read from the observation (the slot clipped into
        the mission)."""
        n_slots = len(self.reference_N2)
        slot = (obs_BD[:, 0] * n_slots + 0.5).astype(np.int64) + ahead  # n/N ≥ 0: rounds to n
        q = obs_BD[:, 1:3] * self.half_2 + self.center_2
        return self.reference_N2[np.minimum(slot, n_slots - 1)] - q

    def heading_inputs_np(self, obs_BD: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(β, f): the heading from q[n] toward q_ref[n+1] (B,) float64, and that offset
        normalised by the area's half extent (B, 2) float32 — a residual actor's extra input."""
        d = self.offsets_np(obs_BD, 1)
        return np.arctan2(d[:, 1], d[:, 0]), (d / self.half_2).astype(np.float32)

    def features_np(self, obs_BD: np.ndarray, aheads: tuple[int, ...]) -> np.ndarray:
        """(B, 2·len(aheads)) float32 offsets to the checkpoints n + ahead, normalised by the
        area's half extent (o[n]'s position scale)."""
        return np.concatenate([self.offsets_np(obs_BD, a) / self.half_2 for a in aheads], axis=1).astype(np.float32)


class UAVActor(nn.Module):
    """π_UAV(o[n], ξ, ω) → θ. Input: the sim's UAV observation.

    `frame=None` (paper): θ = π·tanh(f(o)) ∈ (−π, π). With a `ReferenceFrame` **(ours, on
    our update path)**: θ = wrap(β[n] + π·tanh(f(o))) where β[n] is the heading
    from q[n] toward the next reference checkpoint, read off the observation; the last layer
    starts near zero, so an untrained actor flies the duty path and learning moves it off the
    path only where the critic says that pays. The flight's function class is the same (any θ
    is reachable); only the starting point and the parameterisation differ."""

    def __init__(self, uav_obs_dim: int, hidden: int, frame: ReferenceFrame | None = None) -> None:
        super().__init__()
        # A residual actor also sees the offset to its next checkpoint (from the frame).
        self.net = mlp(uav_obs_dim + (2 if frame is not None else 0), hidden, 1)
        self.frame = frame
        if frame is not None:
            last = self.net[-1]
            assert isinstance(last, nn.Linear)
            with torch.no_grad():
                last.weight.mul_(0.01)
                last.bias.zero_()

    @property
    def residual(self) -> bool:
        return self.frame is not None

    def forward(self, uav_obs_BD: torch.Tensor) -> torch.Tensor:
        return self.heading_and_residual(uav_obs_BD)[0]

    def heading_and_residual(self, uav_obs_BD: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(θ, δ): the heading and, for a residual actor, its turn δ away from the duty path's
        direction (for an absolute actor δ = θ)."""
        if self.frame is None:
            th = math.pi * torch.tanh(self.net(uav_obs_BD).squeeze(-1))
            return th, th
        base, feat = self.frame.heading_inputs_np(uav_obs_BD.detach().numpy())
        x = torch.cat([uav_obs_BD, torch.from_numpy(feat)], dim=-1)
        delta = math.pi * torch.tanh(self.net(x).squeeze(-1))
        th = torch.from_numpy(base).to(delta.dtype) + delta
        return torch.atan2(torch.sin(th), torch.cos(th)), delta


class GroupedLinear(nn.Module):
    """K independent linear maps applied at once: (B, K, I) or (B, I) shared → (B, K, O)."""

    def __init__(self, groups: int, inp: int, out: int) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(inp)  # nn.Linear's default init, per group
        self.weight = nn.Parameter(torch.empty(groups, inp, out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(groups, out).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() == 2:  # the same input to every group
            return torch.einsum("bi,kio->bko", x, self.weight) + self.bias
        return torch.einsum("bki,kio->bko", x, self.weight) + self.bias


class GroupedExperts(nn.Module):
    """K expert networks π_ω,k(o[m]) → |Ω| logits each, as one grouped module: (B, D) → (B, K, W)."""

    def __init__(self, obs_dim: int, hidden: int, num_gds: int, num_ratios: int) -> None:
        super().__init__()
        self.l1 = GroupedLinear(num_gds, obs_dim, hidden)
        self.l2 = GroupedLinear(num_gds, hidden, hidden)
        self.l3 = GroupedLinear(num_gds, hidden, num_ratios)

    def forward(self, obs_BD: torch.Tensor) -> torch.Tensor:
        h = torch.relu(self.l1(obs_BD))
        h = torch.relu(self.l2(h))
        return self.l3(h)


class MoEInference(nn.Module):
    """HDRL-MoE's inference actor: gating π_ξ(o) → K logits (top-U) and K experts → (K, W)
    logits. `masked = True`: the critic sees ξ ⊙ ẑ_ω, so an expert whose GD was not selected
    gets no gradient from that sample."""

    masked = True

    def __init__(
        self, obs_dim: int, hidden: int, num_gds: int, num_ratios: int, expert_hidden: int | None = None
    ) -> None:
        super().__init__()
        self.gating = mlp(obs_dim, hidden, num_gds)
        self.experts = GroupedExperts(obs_dim, expert_hidden or hidden, num_gds, num_ratios)

    def forward(self, obs_BD: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.gating(obs_BD), self.experts(obs_BD)


class MonolithicInference(nn.Module):
    """HDRL's inference actor: one network emitting all K offload logits and all K·|Ω| ratio
    logits from shared layers; no gating, no masking (the critic sees ẑ_ω of every GD)."""

    masked = False

    def __init__(self, obs_dim: int, hidden: int, num_gds: int, num_ratios: int) -> None:
        super().__init__()
        self.num_gds, self.num_ratios = num_gds, num_ratios
        self.net = mlp(obs_dim, hidden, num_gds + num_gds * num_ratios)

    def forward(self, obs_BD: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.net(obs_BD)
        k = self.num_gds
        return out[:, :k], out[:, k:].reshape(-1, k, self.num_ratios)


InferenceActor = Union[MoEInference, MonolithicInference, "EquivariantMoE"]  # noqa: UP007
"""A learned inference actor: the paper's MoE or monolithic network, or the GD-equivariant one
(`agents.equivariant`, `train.actor_arch = equivariant`); each has a numpy snapshot
(`NumpyInference`) for collecting."""


# -- numpy snapshots for acting ---------------------------------------------------------------------
class NumpyUAVActor:
    def __init__(self, actor: UAVActor) -> None:
        self.net = NumpyMLP(actor.net)
        self.frame = actor.frame

    @property
    def residual(self) -> bool:
        return self.frame is not None

    def __call__(self, uav_obs_BD: np.ndarray) -> np.ndarray:
        if self.frame is None:
            return np.float32(math.pi) * np.tanh(self.net(uav_obs_BD)[:, 0])
        base, feat = self.frame.heading_inputs_np(uav_obs_BD)
        delta = np.float32(math.pi) * np.tanh(self.net(np.concatenate([uav_obs_BD, feat], axis=1))[:, 0])
        th = base + delta
        return np.arctan2(np.sin(th), np.cos(th)).astype(np.float32)


class NumpyGroupedExperts:
    def __init__(self, experts: GroupedExperts) -> None:
        w1 = experts.l1.weight.detach().numpy()  # (K, I, H): shared input → one (I, K·H) matmul
        self.k, _, self.h = w1.shape
        self.w1 = np.ascontiguousarray(w1.transpose(1, 0, 2).reshape(w1.shape[1], -1))
        self.b1 = experts.l1.bias.detach().numpy().reshape(-1).copy()
        self.w2, self.b2 = experts.l2.weight.detach().numpy().copy(), experts.l2.bias.detach().numpy().copy()
        self.w3, self.b3 = experts.l3.weight.detach().numpy().copy(), experts.l3.bias.detach().numpy().copy()

    def __call__(self, obs_BD: np.ndarray) -> np.ndarray:
        b = obs_BD.shape[0]
        h = np.maximum(obs_BD @ self.w1 + self.b1, 0.0).reshape(b, self.k, self.h).transpose(1, 0, 2)
        h = np.maximum(np.matmul(h, self.w2) + self.b2[:, None, :], 0.0)
        return (np.matmul(h, self.w3) + self.b3[:, None, :]).transpose(1, 0, 2)


class NumpyInference:
    """A frozen numpy copy of an inference actor (MoE, monolithic or GD-equivariant): obs →
    (z_ξ, z_ω)."""

    def __init__(self, actor: InferenceActor) -> None:
        self.masked = actor.masked
        self.equivariant: NumpyEquivariantMoE | None = None
        self.gating: NumpyMLP | None = None
        self.experts: NumpyGroupedExperts | None = None
        self.net: NumpyMLP | None = None
        if isinstance(actor, EquivariantMoE):
            self.equivariant = NumpyEquivariantMoE(actor)
        elif isinstance(actor, MoEInference):
            self.gating = NumpyMLP(actor.gating)
            self.experts = NumpyGroupedExperts(actor.experts)
        else:
            self.net = NumpyMLP(actor.net)
            self.k, self.w = actor.num_gds, actor.num_ratios

    def __call__(self, obs_BD: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.equivariant is not None:
            return self.equivariant(obs_BD)
        if self.net is not None:
            out = self.net(obs_BD)
            return out[:, : self.k], out[:, self.k :].reshape(-1, self.k, self.w)
        assert self.gating is not None and self.experts is not None
        return self.gating(obs_BD), self.experts(obs_BD)
