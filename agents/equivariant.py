"""GD-equivariant inference actor (issue 21, item 2; `train.actor_arch = equivariant`, ours).

The router's score z_ξ,k and expert k's ratio logits z_ω,k come from two small networks shared
by every GD, each on the shared context (n/N and the UAV position, columns 0..2 of o[n]) and GD
k's own columns of o[n] — its entropy t_k / log C and, when the scenario's observation carries
them, its rate / r_max and its position relative to the UAV (`observation.extra_features`) and
its duty-path outlook for the period (`observation.outlook`).
The MoE's K experts become one weight-shared per-GD head; the paper's K separate experts stay
`agents.networks.MoEInference`. One set of weights runs at any K (the layer sizes do not depend
on K), and permuting the GDs permutes the outputs (tested).

Without the extra features a GD is only its entropy: two GDs with the same t_k get the same
score and ratio (no GD identity), which is what greedy-entropy does for the router but leaves
the experts blind to the channel — train it with `scenario.observation.extra_features=true`.
"""

from __future__ import annotations

import torch
from torch import nn

from agents.networks import mlp

CONTEXT_COLS = 3
"""o[n]'s shared columns: n/N and the UAV position (2)."""


GD_COLUMN_LAYOUTS = {1: "t", 3: "t + outlook", 4: "t + extra", 6: "t + extra + outlook"}
"""Per-GD columns of o[n] (`ObservationConfig.per_gd_columns`) and what they hold."""


def gd_feature_width(obs_dim: int, num_gds: int) -> int:
    """Per-GD columns of o[n]: 1 (t_k), + 3 with the extra features (rate_k, Δx_k, Δy_k), + 2
    with the outlook (capacity share, fitting ratio) — `marl_uav.sim.observe.observation`."""
    f, rest = divmod(obs_dim - CONTEXT_COLS, num_gds) if num_gds > 0 else (0, 1)
    if rest or f not in GD_COLUMN_LAYOUTS:
        raise ValueError(
            f"o[n] of width {obs_dim} is not 3 + F·K for K = {num_gds} with F in {sorted(GD_COLUMN_LAYOUTS)}"
        )
    return f


def per_gd_observation(obs_BD: torch.Tensor, num_gds: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(context (B, 3), GD features (B, K, F)) read off o[n] = (n/N, q, t_1..t_K[, rates_K,
    (Δx, Δy)_K][, (cap share)_K, (fitting ratio)_K]) (`marl_uav.sim.observe.observation`)."""
    k = num_gds
    f = gd_feature_width(obs_BD.shape[1], k)
    cols = [obs_BD[:, CONTEXT_COLS : CONTEXT_COLS + k].unsqueeze(-1)]
    at = CONTEXT_COLS + k
    if f in (4, 6):
        cols.append(obs_BD[:, at : at + k].unsqueeze(-1))
        cols.append(obs_BD[:, at + k : at + 3 * k].reshape(-1, k, 2))
        at += 3 * k
    if f in (3, 6):
        cols.append(obs_BD[:, at : at + 2 * k].reshape(-1, 2, k).transpose(1, 2))
    if len(cols) == 1:
        return obs_BD[:, :CONTEXT_COLS], cols[0]
    return obs_BD[:, :CONTEXT_COLS], torch.cat(cols, dim=-1)


MASKED_LOGIT = -1.0e9
"""The ratio logit of a masked ratio: its softmax weight is 0 in float32 and no Gumbel draw lifts
it; finite, so relaxed probabilities and their gradients stay finite."""


def feasible_ratios(obs_BD: torch.Tensor, num_gds: int, fractions_W: torch.Tensor) -> torch.Tensor:
    """(B, K, W) bool: ratio w fits GD k per o[n]'s outlook — its fraction of ω_max is at most the
    GD's fitting-ratio column, the last K columns of o[n] (`marl_uav.sim.observe.duty_outlook`).
    Ratio 0 (answer locally) always fits."""
    fit_BK = obs_BD[:, -num_gds:]
    return fractions_W <= fit_BK.unsqueeze(-1)


class EquivariantMoE(nn.Module):
    """Router score and expert ratio logits from one network each, shared over GDs:
    (B, D) → (z_ξ (B, K), z_ω (B, K, W)). `masked = True` as the MoE: the critic sees ξ ⊙ ẑ_ω.

    With `ratio_fractions` (ω / ω_max of every ratio, `marl_uav.sim.observe.ratio_fractions`;
    `train.expert_mask = outlook`) the logits of the ratios that do not fit the GD's window on
    the duty path (o[n]'s outlook) are `MASKED_LOGIT`."""

    masked = True

    def __init__(
        self,
        obs_dim: int,
        hidden: int,
        num_gds: int,
        num_ratios: int,
        expert_hidden: int,
        ratio_fractions: tuple[float, ...] | None = None,
    ) -> None:
        super().__init__()
        self.num_gds = num_gds
        f = gd_feature_width(obs_dim, num_gds)
        self.feature_width = f
        self.router = mlp(CONTEXT_COLS + f, hidden, 1)
        self.expert = mlp(CONTEXT_COLS + f, expert_hidden, num_ratios)
        self.fractions_W: torch.Tensor | None = None
        if ratio_fractions is not None:
            if f not in (3, 6):
                raise ValueError("EquivariantMoE: ratio_fractions mask by o[n]'s outlook; the observation has none")
            if len(ratio_fractions) != num_ratios or ratio_fractions[0] != 0.0:
                raise ValueError(
                    f"EquivariantMoE: ratio_fractions: expected {num_ratios} fractions starting at 0.0, "
                    f"got {ratio_fractions}"
                )
            self.fractions_W = torch.tensor(ratio_fractions, dtype=torch.float32)

    def forward(self, obs_BD: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        k = (obs_BD.shape[1] - CONTEXT_COLS) // self.feature_width  # any K: the weights do not depend on it
        ctx, gd = per_gd_observation(obs_BD, k)
        x = torch.cat([ctx.unsqueeze(1).expand(-1, k, -1), gd], dim=-1)
        z_om = self.expert(x)
        if self.fractions_W is not None:
            z_om = z_om.masked_fill(~feasible_ratios(obs_BD, k, self.fractions_W), MASKED_LOGIT)
        return self.router(x).squeeze(-1), z_om
