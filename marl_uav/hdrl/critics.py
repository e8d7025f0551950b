"""The flat critic(s) Q(o, ã) (the paper's) and what the learner builds their input from.

The joint relaxed action the critic sees is ã = [θ, ẑ_ξ, ξ ⊙ ẑ_ω] ∈ R^{H + K + K·W}
(`action_dim`); before a period's decision its inference part is zero. The learner's alone:
nothing that acts imports this module (the acting networks are `agents.networks`). The per-GD
factorised critic (ours) is `marl_uav.hdrl.factorised_critic`.
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Callable, Sequence
from typing import TypeVar

import torch
from torch import nn

from agents.mlp import mlp


def action_dim(num_gds: int, num_ratios: int, heading_dim: int = 1) -> int:
    """Dimension of ã = [θ, ẑ_ξ, ξ ⊙ ẑ_ω]: H + K + K·|Ω| (H = 1 for the angle θ, 2 for
    (cos θ, sin θ))."""
    return heading_dim + num_gds + num_gds * num_ratios


HEADING_DIMS = {"angle": 1, "unit": 2}
"""Width of the heading's slot in ã for each heading encoding (`UpdatePath.heading_encoding`)."""


def heading_features(theta_B: torch.Tensor, encoding: str) -> torch.Tensor:
    """The heading as the critic sees it: (B, 1) the angle θ (paper), or (B, 2) (cos θ, sin θ),
    which is continuous across ±π (the angle jumps by 2π there although the flight does not)."""
    if encoding == "unit":
        return torch.stack([torch.cos(theta_B), torch.sin(theta_B)], dim=-1)
    return theta_B.unsqueeze(-1)


def angle_heading(theta: torch.Tensor) -> torch.Tensor:
    """θ as the paper's critic sees it: the angle itself (`assemble_action` adds its axis)."""
    return theta


def unit_heading(theta: torch.Tensor) -> torch.Tensor:
    """θ as our critic sees it: (cos θ, sin θ), continuous across ±π."""
    return heading_features(theta, "unit")


HEAD_FEATURES: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {"angle": angle_heading, "unit": unit_heading}
"""What the update feeds the critic for θ under each heading encoding (`UpdatePath.head_features`)."""


def assemble_action(
    theta_B: torch.Tensor, zxi_BK: torch.Tensor, zom_BKW: torch.Tensor, xi_BK: torch.Tensor, *, masked: bool
) -> torch.Tensor:
    """ã = [θ, ẑ_ξ, (ξ ⊙) ẑ_ω] as (B, H + K + K·W). θ is (B,) (the angle, H = 1) or already
    encoded as (B, H) (`heading_features`). Pass zero ẑ at slots before a decision."""
    zom = zom_BKW * xi_BK.unsqueeze(-1) if masked else zom_BKW
    head = theta_B.unsqueeze(-1) if theta_B.dim() == 1 else theta_B
    return torch.cat([head, zxi_BK, zom.flatten(1)], dim=-1)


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


M = TypeVar("M", bound=nn.Module)


def frozen_copy(net: M) -> M:
    """A target network: a copy of `net` that no optimiser steps (no gradient)."""
    target = copy.deepcopy(net)
    target.requires_grad_(False)
    return target


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """φ' ← τ φ + (1 − τ) φ' (in place)."""
    with torch.no_grad():
        t: list[torch.Tensor] = list(target.parameters())
        s: list[torch.Tensor] = list(source.parameters())
        torch._foreach_mul_(t, 1.0 - tau)
        torch._foreach_add_(t, s, alpha=tau)


def candidate_sets(num_gds: int, u: int, limit: int) -> torch.Tensor | None:
    """(C, K) every U-subset as a 0/1 matrix when C(K, U) ≤ limit, else None."""
    if math.comb(num_gds, u) > limit:
        return None
    rows = [[1.0 if j in c else 0.0 for j in range(num_gds)] for c in itertools.combinations(range(num_gds), u)]
    return torch.tensor(rows)
