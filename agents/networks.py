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

import torch
from torch import nn


def action_dim(num_gds: int, num_ratios: int) -> int:
    """Dimension of ã = [θ, ẑ_ξ, ξ ⊙ ẑ_ω]: 1 + K + K·|Ω|."""
    return 1 + num_gds + num_gds * num_ratios


def mlp(inp: int, hidden: int, out: int) -> nn.Sequential:
    """Two hidden ReLU layers."""
    return nn.Sequential(
        nn.Linear(inp, hidden),
        nn.ReLU(inplace=True),
        nn.Linear(hidden, hidden),
        nn.ReLU(inplace=True),
        nn.Linear(hidden, out),
    )


class UAVActor(nn.Module):
    """π_UAV(o[n], ξ, ω) → θ = π·tanh(·) ∈ (−π, π). Input: the sim's UAV observation."""

    def __init__(self, uav_obs_dim: int, hidden: int) -> None:
        super().__init__()
        self.net = mlp(uav_obs_dim, hidden, 1)

    def forward(self, uav_obs_BD: torch.Tensor) -> torch.Tensor:
        return math.pi * torch.tanh(self.net(uav_obs_BD).squeeze(-1))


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


InferenceActor = MoEInference | MonolithicInference


def assemble_action(
    theta_B: torch.Tensor, zxi_BK: torch.Tensor, zom_BKW: torch.Tensor, xi_BK: torch.Tensor, *, masked: bool
) -> torch.Tensor:
    """ã = [θ, ẑ_ξ, (ξ ⊙) ẑ_ω] as (B, 1 + K + K·W). Pass zero ẑ at slots before a decision."""
    zom = zom_BKW * xi_BK.unsqueeze(-1) if masked else zom_BKW
    return torch.cat([theta_B.unsqueeze(-1), zxi_BK, zom.flatten(1)], dim=-1)


def gumbel_softmax(logits: torch.Tensor, tau: float, gumbel: torch.Tensor) -> torch.Tensor:
    """softmax((z + g) / τ) over the last axis, g ~ Gumbel(0, 1) given (reparameterised)."""
    return torch.softmax((logits + gumbel) / tau, dim=-1)


class Critics(nn.Module):
    """One or more critics Q_g(o[n], ã[n]_g). The unified critic (paper) sees all of ã; the
    decentralised ablation has one critic per agent group (uav: θ; router: ẑ_ξ; experts:
    ξ ⊙ ẑ_ω), each seeing only its group's slice. forward → (G, B)."""

    GROUPS = ("uav", "router", "experts")

    def __init__(self, obs_dim: int, hidden: int, num_gds: int, num_ratios: int, *, decentralised: bool) -> None:
        super().__init__()
        k, w = num_gds, num_ratios
        if decentralised:
            self.slices: Sequence[tuple[int, int]] = ((0, 1), (1, 1 + k), (1 + k, 1 + k + k * w))
            self.names: tuple[str, ...] = self.GROUPS
        else:
            self.slices = ((0, action_dim(k, w)),)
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


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """φ' ← τ φ + (1 − τ) φ' (in place)."""
    with torch.no_grad():
        t: list[torch.Tensor] = list(target.parameters())
        s: list[torch.Tensor] = list(source.parameters())
        torch._foreach_mul_(t, 1.0 - tau)
        torch._foreach_add_(t, s, alpha=tau)


# -- numpy snapshots for acting ---------------------------------------------------------------------
# Collecting steps the actors at tiny batches (B = 1 … E) every slot, where torch's per-call
# overhead (~100 µs per MLP) dominates; a float32 numpy copy of the weights, taken once per
# collection (the weights change only in updates), runs the same MLP in ~10 µs.
import numpy as np  # noqa: E402


class NumpyMLP:
    """A frozen float32 copy of an `mlp` (Linear/ReLU stack)."""

    def __init__(self, seq: nn.Sequential) -> None:
        lins = [m for m in seq if isinstance(m, nn.Linear)]
        self.layers = [(m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy()) for m in lins]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        last = len(self.layers) - 1
        for i, (w, b) in enumerate(self.layers):
            x = x @ w + b
            if i < last:
                np.maximum(x, 0.0, out=x)
        return x


class NumpyUAVActor:
    def __init__(self, actor: UAVActor) -> None:
        self.net = NumpyMLP(actor.net)

    def __call__(self, uav_obs_BD: np.ndarray) -> np.ndarray:
        return np.float32(math.pi) * np.tanh(self.net(uav_obs_BD)[:, 0])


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
    """A frozen numpy copy of an inference actor (MoE or monolithic): obs → (z_ξ, z_ω)."""

    def __init__(self, actor: MoEInference | MonolithicInference) -> None:
        self.masked = actor.masked
        if isinstance(actor, MoEInference):
            self.gating: NumpyMLP | None = NumpyMLP(actor.gating)
            self.experts: NumpyGroupedExperts | None = NumpyGroupedExperts(actor.experts)
            self.net: NumpyMLP | None = None
        else:
            self.gating = self.experts = None
            self.net = NumpyMLP(actor.net)
            self.k, self.w = actor.num_gds, actor.num_ratios

    def __call__(self, obs_BD: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.net is not None:
            out = self.net(obs_BD)
            return out[:, : self.k], out[:, self.k :].reshape(-1, self.k, self.w)
        assert self.gating is not None and self.experts is not None
        return self.gating(obs_BD), self.experts(obs_BD)
