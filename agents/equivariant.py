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

import functools

import numpy as np
import torch
from torch import nn

from agents.mlp import NumpyMLP, mlp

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


@functools.lru_cache(maxsize=64)
def input_columns(obs_dim: int, num_gds: int) -> np.ndarray:
    """(K, 3 + F) int64: the o[n] columns of GD k's network input — the shared context
    (columns 0..2), then its own columns in `per_gd_observation`'s order (t_k[, rate_k, Δx_k,
    Δy_k][, capacity share_k, fitting ratio_k]). One gather `obs[:, cols]` builds the input of
    every GD at once (torch or numpy: the same values); read-only."""
    k = num_gds
    f = gd_feature_width(obs_dim, k)
    r = np.arange(k)
    own = [CONTEXT_COLS + r]
    at = CONTEXT_COLS + k
    if f in (4, 6):  # rates (K), then (Δx, Δy) interleaved per GD (2K)
        own += [at + r, at + k + 2 * r, at + k + 2 * r + 1]
        at += 3 * k
    if f in (3, 6):  # capacity shares (K), then fitting ratios (K)
        own += [at + r, at + k + r]
    ctx = np.broadcast_to(np.arange(CONTEXT_COLS), (k, CONTEXT_COLS))
    cols = np.concatenate([ctx, np.stack(own, axis=1)], axis=1)
    cols.setflags(write=False)
    return cols


def per_gd_observation(obs_BD: torch.Tensor, num_gds: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(context (B, 3), GD features (B, K, F)) read off o[n] = (n/N, q, t_1..t_K[, rates_K,
    (Δx, Δy)_K][, (cap share)_K, (fitting ratio)_K]) (`marl_uav.sim.observe.observation`)."""
    cols = torch.from_numpy(input_columns(obs_BD.shape[1], num_gds)[:, CONTEXT_COLS:].copy())
    return obs_BD[:, :CONTEXT_COLS], obs_BD[:, cols]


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
        self._cols_key: tuple[int, int] | None = None
        self._cols = torch.zeros((0, 0), dtype=torch.long)

    def forward(self, obs_BD: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b, d = obs_BD.shape
        k = (d - CONTEXT_COLS) // self.feature_width  # any K: the weights do not depend on it
        # Every GD's input [context, own columns] in one gather, as (B·K, 3 + F) rows: the MLPs
        # then do the same arithmetic as on (B, K, ·) (bit for bit, tested), but a 3-d input
        # makes every in-place ReLU of `mlp` act on a view, which autograd pays for with a copy
        # of the whole activation (CopySlices) — at K = 64 about a third of the actor's backward.
        x = obs_BD[:, self._columns(d, k)].view(b * k, -1)
        z_om = self.expert(x).view(b, k, -1)
        if self.fractions_W is not None:
            z_om = z_om.masked_fill(~feasible_ratios(obs_BD, k, self.fractions_W), MASKED_LOGIT)
        return self.router(x).view(b, k), z_om

    def _columns(self, obs_dim: int, num_gds: int) -> torch.Tensor:
        key = (obs_dim, num_gds)
        if self._cols_key != key:
            self._cols = torch.from_numpy(input_columns(obs_dim, num_gds).copy())
            self._cols_key = key
        return self._cols


class NumpyEquivariantMoE:
    """A frozen float32 numpy copy of an `EquivariantMoE` for acting (`TeamParts.frozen`):
    obs (B, D) → (z_ξ (B, K), z_ω (B, K, W)), the same gather and MLPs (pinned to the torch
    module by a test; float32 matmuls in another library, so equal to ~1e-6, not bit for bit)."""

    masked = True

    def __init__(self, actor: EquivariantMoE) -> None:
        self.feature_width = actor.feature_width
        self.router = NumpyMLP(actor.router)
        self.expert = NumpyMLP(actor.expert)
        self.fractions_W = None if actor.fractions_W is None else actor.fractions_W.numpy().copy()

    def __call__(self, obs_BD: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        b, d = obs_BD.shape
        k = (d - CONTEXT_COLS) // self.feature_width
        x = obs_BD[:, input_columns(d, k)].reshape(b * k, -1)
        z_om = self.expert(x).reshape(b, k, -1)
        if self.fractions_W is not None:  # `feasible_ratios`' mask, on numpy
            z_om = np.where(self.fractions_W <= obs_BD[:, -k:, None], z_om, np.float32(MASKED_LOGIT))
        return self.router(x).reshape(b, k), z_om
