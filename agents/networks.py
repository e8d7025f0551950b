"""The HDRL-MoE networks (paper §IV): UAV actor, gating network, K grouped experts, the HDRL
monolithic inference network, and the critic(s) Q(o, ã).

Shapes: B batch, K GDs, W = |Ω| ratios (including 0), D observation dim. The joint relaxed
action the critic sees is ã = [θ, ẑ_ξ, ξ ⊙ ẑ_ω] ∈ R^{1 + K + K·W} (`action_dim`); before a
period's decision its inference part is zero.

Pure torch modules: no simulator, no RNG of their own (initialisation uses torch's global
generator, which the learner seeds through `torch.random.fork_rng`). The K experts are one
grouped module (batched `einsum` over K), not a Python loop, so K = 64 costs one matmul per
layer.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Union

import numpy as np
import torch
from torch import nn

from agents.equivariant import EquivariantMoE, NumpyEquivariantMoE
from agents.mlp import NumpyMLP, mlp


def action_dim(num_gds: int, num_ratios: int, heading_dim: int = 1) -> int:
    """Dimension of ã = [θ, ẑ_ξ, ξ ⊙ ẑ_ω]: H + K + K·|Ω| (H = 1 for the angle θ, 2 for
    (cos θ, sin θ))."""
    return heading_dim + num_gds + num_gds * num_ratios


HEADING_DIMS = {"angle": 1, "unit": 2}
"""Width of the heading's slot in ã for each `train.heading_encoding`."""


def heading_features(theta_B: torch.Tensor, encoding: str) -> torch.Tensor:
    """The heading as the critic sees it: (B, 1) the angle θ (paper), or (B, 2) (cos θ, sin θ),
    which is continuous across ±π (the angle jumps by 2π there although the flight does not)."""
    if encoding == "unit":
        return torch.stack([torch.cos(theta_B), torch.sin(theta_B)], dim=-1)
    return theta_B.unsqueeze(-1)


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

    `frame=None` (paper): θ = π·tanh(f(o)) ∈ (−π, π). With a `ReferenceFrame` **(ours,
    `train.heading_head = residual`)**: θ = wrap(β[n] + π·tanh(f(o))) where β[n] is the heading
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


def assemble_action(
    theta_B: torch.Tensor, zxi_BK: torch.Tensor, zom_BKW: torch.Tensor, xi_BK: torch.Tensor, *, masked: bool
) -> torch.Tensor:
    """ã = [θ, ẑ_ξ, (ξ ⊙) ẑ_ω] as (B, H + K + K·W). θ is (B,) (the angle, H = 1) or already
    encoded as (B, H) (`heading_features`). Pass zero ẑ at slots before a decision."""
    zom = zom_BKW * xi_BK.unsqueeze(-1) if masked else zom_BKW
    head = theta_B.unsqueeze(-1) if theta_B.dim() == 1 else theta_B
    return torch.cat([head, zxi_BK, zom.flatten(1)], dim=-1)


def gumbel_softmax(logits: torch.Tensor, tau: float, gumbel: torch.Tensor) -> torch.Tensor:
    """softmax((z + g) / τ) over the last axis, g ~ Gumbel(0, 1) given (reparameterised)."""
    return torch.softmax((logits + gumbel) / tau, dim=-1)


def relaxed_top_k(scores: torch.Tensor, k: int, tau: float) -> torch.Tensor:
    """Relaxed k-hot vector of the top-k of `scores` over the last axis (successive softmax,
    Xie & Ermon 2019, "Reparameterizable subset sampling via continuous relaxations"): k
    softmaxes at temperature τ, each after down-weighting what the previous ones picked by
    log(1 − α). Sums to k; as τ → 0 it tends to the k-hot vector of top-k(scores). With
    scores = z + g (Gumbel) its hard sample is the Gumbel-top-k. `agents.learned.relaxed_top_k_np`
    is the numpy spelling (the collector's), pinned to this one by a test."""
    s = scores
    alpha = torch.zeros_like(scores)
    out = torch.zeros_like(scores)
    tiny = torch.finfo(scores.dtype).tiny
    for _ in range(k):
        s = s + torch.log(torch.clamp(1.0 - alpha, min=tiny))
        alpha = torch.softmax(s / tau, dim=-1)
        out = out + alpha
    return out


def hard_top_k(scores: torch.Tensor, k: int) -> torch.Tensor:
    """{0, 1} mask of the k largest entries of the last axis (ties to the lower index, as
    `marl_uav.sim.offload.top_u`)."""
    order = torch.argsort(scores, dim=-1, descending=True, stable=True)[..., :k]  # stable: ties keep index order
    return torch.zeros_like(scores).scatter_(-1, order, 1.0)


class Critics(nn.Module):
    """One or more critics Q_g(o[n], ã[n]_g). The unified critic (paper) sees all of ã; the
    decentralised ablation has one critic per agent group (uav: θ; router: ẑ_ξ; experts:
    ξ ⊙ ẑ_ω), each seeing only its group's slice. forward → (G, B)."""

    GROUPS = ("uav", "router", "experts")

    def __init__(
        self,
        obs_dim: int,
        hidden: int,
        num_gds: int,
        num_ratios: int,
        *,
        decentralised: bool,
        heading_dim: int = 1,
    ) -> None:
        super().__init__()
        k, w, h = num_gds, num_ratios, heading_dim
        if decentralised:
            self.slices: Sequence[tuple[int, int]] = ((0, h), (h, h + k), (h + k, h + k + k * w))
            self.names: tuple[str, ...] = self.GROUPS
        else:
            self.slices = ((0, action_dim(k, w, h)),)
            self.names = ("unified",)
        self.nets = nn.ModuleList(mlp(obs_dim + (b - a), hidden, 1) for a, b in self.slices)

    @property
    def num_critics(self) -> int:
        return len(self.nets)

    def forward(self, obs_BD: torch.Tensor, action_BA: torch.Tensor) -> torch.Tensor:
        return torch.stack(
            [
                net(torch.cat([obs_BD, action_BA[:, a:b]], dim=-1)).squeeze(-1)
                for net, (a, b) in zip(self.nets, self.slices)
            ]
        )

    def score_subsets(
        self,
        obs_DO: torch.Tensor,
        head_DH: torch.Tensor,
        zom_DKW: torch.Tensor,
        cand_CDK: torch.Tensor,
        *,
        masked: bool,
    ) -> torch.Tensor:
        """(C, D) Σ_g Q_g(o_d, [head_d, 1_S, 1_S ⊙ ẑ_ω,d]) for every candidate subset S = cand[c, d]
        — what `forward` gives on the assembled actions, but with the first layer factorised:
        its action part is a sum over the selected GDs of per-GD vectors (computed once per state),
        so C candidates cost one (C, K) × (K, H) product per state instead of C full passes."""
        d, k, w = zom_DKW.shape
        h_dim = head_DH.shape[1]
        full = torch.cat([head_DH, torch.zeros(d, k), zom_DKW.flatten(1) if not masked else torch.zeros(d, k * w)], 1)
        total = torch.zeros(cand_CDK.shape[:2])
        o = obs_DO.shape[1]
        for net, (a, b) in zip(self.nets, self.slices):
            assert isinstance(net, nn.Sequential)
            first = net[0]
            assert isinstance(first, nn.Linear)
            wt = first.weight  # (H, O + b − a)
            base = obs_DO @ wt[:, :o].T + first.bias + full[:, a:b] @ wt[:, o:].T  # (D, H)
            # Per-GD contribution of selecting k: its ẑ_ξ column, plus its masked ẑ_ω block.
            per_gd = torch.zeros(d, k, wt.shape[0])
            xi_lo, xi_hi = max(a, h_dim), min(b, h_dim + k)
            if xi_lo < xi_hi:
                cols = wt[:, o + xi_lo - a : o + xi_hi - a]  # (H, ·)
                per_gd[:, xi_lo - h_dim : xi_hi - h_dim] += cols.T.unsqueeze(0)
            om_lo = max(a, h_dim + k)
            if masked and om_lo < b:
                blocks = wt[:, o + om_lo - a : o + b - a].T.reshape(k, w, -1)  # (K, W, H)
                per_gd = per_gd + torch.einsum("dkw,kwh->dkh", zom_DKW, blocks)
            h = base.unsqueeze(0) + torch.einsum("cdk,dkh->cdh", cand_CDK, per_gd)
            total = total + net[1:](h).squeeze(-1)
        return total


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """φ' ← τ φ + (1 − τ) φ' (in place)."""
    with torch.no_grad():
        t: list[torch.Tensor] = list(target.parameters())
        s: list[torch.Tensor] = list(source.parameters())
        torch._foreach_mul_(t, 1.0 - tau)
        torch._foreach_add_(t, s, alpha=tau)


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
