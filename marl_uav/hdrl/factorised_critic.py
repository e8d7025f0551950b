"""A per-GD factorised critic (issue 21, item 1; `train.critic_arch = factorised`, ours).

    Q(o[n], ã[n]) = V(c[n], θ[n]) + active[n] · Σ_k g(c_p, θ_p, x_p,k, ẑ_ξ,p,k, (ξ ⊙) ẑ_ω,p,k)

* V — the context/heading term: an MLP over the critic's whole input at slot n (o[n] with the
  phase, reference offsets and fingerprint where configured) and the heading θ[n]. It sees no
  inference action, so it is a state(-heading) baseline: the deviation cost, the slot, and the
  value of the periods still to come.
* g — one per-GD term, the *same* weights for every GD (value decomposition over the GDs an
  action touches, cf. VDN's over agents): the period's shared context c_p (n/N, the UAV position,
  the critic's extra inputs — phase, reference offsets, fingerprint — and the heading, all at the
  period's decision slot), GD k's own features x_p,k (its entropy t_k / log C, its position
  relative to the UAV, its mean-channel rate now / r_max — `GDGeometry`) and GD k's part of the
  action (its selection ẑ_ξ,k and its (masked) ratio vector ẑ_ω,k).
* The per-GD terms are evaluated once per period (at its decision slot, B·P·K rows) and spread
  over the period's active slots (zero before the decision), not per slot: B·N·K rows would be
  N_sync × more work for a decision that is a per-period one. The target critic evaluates them
  only at the bootstrap slots where they count (with period targets and N_local ≥ 1 none: a
  period's first slot is before its decision, so Q' = V' there).

Cost (docs/results/factorised_critic.md, "Cost"): per update the per-GD rows are B·P·K (49,152
at K = 64 with B = 64, P = 12) for g and for the equivariant actor's two MLPs. g's and the
actor's MLPs run on 2-d (rows, ·) inputs — on a 3-d input every in-place ReLU acts on a view
and autograd copies the whole activation (CopySlices): ≈ 25 % of a K = 64 update's profiled
self time was those copies;
GD features are written straight to float32 once per update and reused by the target. What is
left at K = 64 is arithmetic: the actor's 64-wide router, g, V on B·N rows, the relaxed top-U.

Because Q is additive over GDs, its argmax over the U-subsets S is exact and cheap: the top-U of
the per-GD marginal values m_k = g(·, 1, ẑ_ω,k) − g(·, 0, 0) (`marginal_values`); the
critic-guided gating step needs no C(K, U) enumeration, no one-swap sampling and no row cap.
Permuting the GDs (features and actions jointly) leaves Q unchanged (tested).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from agents.mlp import mlp
from marl_uav.config import ChannelConfig
from marl_uav.sim.channel import rates
from marl_uav.sim.world import World

GD_FEATURES = 4
"""Per-GD feature width of `GDGeometry.features` without the outlook: t_k / log C, Δx, Δy,
rate / r_max; the outlook (`observation.outlook`) adds its two columns."""


@dataclass(frozen=True, eq=False)
class GDGeometry:
    """What the factorised critic knows of the GDs beside o[n]: their positions and the channel,
    to turn the UAV position read off o[n] into per-GD geometry (o[n] = (n/N, (q − centre)/half,
    t_1..t_K, …), `marl_uav.sim.observe`)."""

    gd_xy_K2: np.ndarray
    center_2: np.ndarray
    half_2: np.ndarray
    altitude_m: float
    channel: ChannelConfig
    max_rate: float
    outlook_col: int | None = None
    """First column of o[n]'s outlook block (2K columns: capacity shares, fitting ratios), or
    None when the scenario's observation has none."""

    @classmethod
    def of(cls, world: World) -> GDGeometry:
        cfg = world.cfg
        return cls(
            gd_xy_K2=np.asarray(world.gd_xy_K2, dtype=np.float64),
            center_2=np.asarray(cfg.area.center, dtype=np.float64),
            half_2=np.asarray(cfg.area.half_extent, dtype=np.float64),
            altitude_m=float(cfg.flight.altitude_m),
            channel=cfg.channel,
            max_rate=world.max_rate,
            outlook_col=(3 + (cfg.observation.per_gd_columns - 2) * world.num_gds if cfg.observation.outlook else None),
        )

    @property
    def num_gds(self) -> int:
        return len(self.gd_xy_K2)

    @property
    def feature_width(self) -> int:
        """Per-GD columns `features` returns."""
        return GD_FEATURES + (0 if self.outlook_col is None else 2)

    def features(self, obs_RD: torch.Tensor) -> torch.Tensor:
        """(R, K, F) float32 per-GD features from observations (R, D): the entropy column t_k,
        the GD's position relative to the UAV (normalised as o[n]'s position), its mean-channel
        rate at the UAV's position (the sim's `channel.rates`, no shadowing) over r_max and,
        with the outlook, o[n]'s two outlook columns of the GD (F = `feature_width`)."""
        o = obs_RD.detach().numpy()
        r, k = o.shape[0], self.num_gds
        q_R2 = o[:, 1:3].astype(np.float64) * self.half_2 + self.center_2
        # Written straight into the float32 output (float64 results rounded on assignment, as
        # `astype` rounds them): no float64 (R, K, F) concatenation.
        out = np.empty((r, k, self.feature_width), dtype=np.float32)
        out[:, :, 0] = o[:, 3 : 3 + k]
        out[:, :, 1:3] = (self.gd_xy_K2[None] - q_R2[:, None, :]) / self.half_2
        out[:, :, 3] = rates(q_R2, self.gd_xy_K2, self.altitude_m, self.channel) / self.max_rate
        if self.outlook_col is not None:
            a = self.outlook_col
            out[:, :, 4:6] = o[:, a : a + 2 * k].reshape(-1, 2, k).transpose(0, 2, 1)
        return torch.from_numpy(out)


class FactorisedCritic(nn.Module):
    """Q = V(critic input, heading) + Σ_k g(context, heading, GD k's features, GD k's action);
    one g for all GDs. Interface of one unified critic (`num_critics = 1`)."""

    names = ("unified",)

    def __init__(
        self,
        critic_dim: int,
        context_dim: int,
        num_ratios: int,
        hidden: int,
        gd_hidden: int,
        heading_dim: int,
        gd_features: int = GD_FEATURES,
    ) -> None:
        super().__init__()
        self.value = mlp(critic_dim + heading_dim, hidden, 1)
        self._own_width = gd_features + 1 + num_ratios
        self.per_gd = mlp(context_dim + heading_dim + self._own_width, gd_hidden, 1)

    @property
    def num_critics(self) -> int:
        return 1

    def state_value(self, cobs_RC: torch.Tensor, head_RH: torch.Tensor) -> torch.Tensor:
        """(R,) V(c, θ)."""
        return self.value(torch.cat([cobs_RC, head_RH], dim=-1)).squeeze(-1)

    def gd_terms(
        self,
        ctx_RC: torch.Tensor,
        head_RH: torch.Tensor,
        gd_RKF: torch.Tensor,
        zx_RK: torch.Tensor,
        zom_RKW: torch.Tensor,
    ) -> torch.Tensor:
        """(R, K) g for every GD: shared context and heading, GD k's features, ẑ_ξ,k and its
        ratio vector (already masked where the critic sees ξ ⊙ ẑ_ω)."""
        own = torch.cat([gd_RKF, zx_RK.unsqueeze(-1), zom_RKW], dim=-1)
        return self._tail(self._shared(ctx_RC, head_RH).unsqueeze(1) + own @ self._first_own().T)

    # g's first layer split in two: the shared part once per row (R, H), GD k's own part per GD
    # (R, K, H) — the same affine map as on [shared, own], without copying the shared inputs K
    # times. Its columns: [context, heading | GD features, ẑ_ξ,k, ẑ_ω,k].
    def _first(self) -> nn.Linear:
        first = self.per_gd[0]
        assert isinstance(first, nn.Linear)
        return first

    def _first_own(self) -> torch.Tensor:
        """(H, F + 1 + W) the first layer's weights on GD k's own inputs."""
        first = self._first()
        return first.weight[:, first.in_features - self._own_width :]

    def _shared(self, ctx_RC: torch.Tensor, head_RH: torch.Tensor) -> torch.Tensor:
        """(R, H) the first layer on the shared inputs, bias included."""
        first = self._first()
        c = first.in_features - self._own_width
        return torch.addmm(first.bias, torch.cat([ctx_RC, head_RH], dim=-1), first.weight[:, :c].T)

    def _tail(self, h_RKH: torch.Tensor) -> torch.Tensor:
        """(R, K) g from its first layer's pre-activations. On (R·K, H) rows: bit for bit what
        it gives on (R, K, H), without autograd's copy of each activation that an in-place ReLU
        on a 3-d view costs (CopySlices)."""
        r, k = h_RKH.shape[:2]
        return self.per_gd[1:](h_RKH.reshape(r * k, -1)).view(r, k)

    def marginal_values(
        self,
        ctx_RC: torch.Tensor,
        head_RH: torch.Tensor,
        gd_RKF: torch.Tensor,
        zom_RKW: torch.Tensor,
        *,
        masked: bool,
    ) -> torch.Tensor:
        """(R, K) m_k = g(·, ẑ_ξ,k = 1, ẑ_ω,k) − g(·, 0, 0 or ẑ_ω,k unmasked): what selecting
        GD k (with these ratio probabilities) adds to Q. Q(S) = const + Σ_{k∈S} m_k, so top-U(m)
        is Q's exact argmax over the U-subsets. The two terms share the first layer's shared
        and GD-feature parts (the same values as two `gd_terms` calls to float rounding, tested
        to 1e-5); the rest of g runs on each (one batch of both would copy them, 2·R·K rows ×
        H, which costs more than the second call saves)."""
        f = gd_RKF.shape[2]
        w_own = self._first_own()
        base = self._shared(ctx_RC, head_RH).unsqueeze(1) + gd_RKF @ w_own[:, :f].T
        w_xi, w_om = w_own[:, f], w_own[:, f + 1 :]
        on = base + w_xi + zom_RKW @ w_om.T
        off = base if masked else base + zom_RKW @ w_om.T
        return self._tail(on) - self._tail(off)

    def score_subsets(
        self,
        cobs_DC: torch.Tensor,
        ctx_DC: torch.Tensor,
        head_DH: torch.Tensor,
        gd_DKF: torch.Tensor,
        zom_DKW: torch.Tensor,
        cand_CDK: torch.Tensor,
        *,
        masked: bool,
    ) -> torch.Tensor:
        """(C, D) Q at a decision state for each candidate subset S = cand[c, d] with
        ẑ_ξ = 1_S and ratio vectors ẑ_ω (masked by 1_S when `masked`): V plus the sum of the
        per-GD terms, each GD's two terms (selected / not) computed once."""
        d, k = cand_CDK.shape[1:]
        v = self.state_value(cobs_DC, head_DH)
        off_om = torch.zeros_like(zom_DKW) if masked else zom_DKW
        off = self.gd_terms(ctx_DC, head_DH, gd_DKF, torch.zeros(d, k), off_om)
        m = self.marginal_values(ctx_DC, head_DH, gd_DKF, zom_DKW, masked=masked)
        return v + off.sum(dim=-1) + (cand_CDK * m).sum(dim=-1)


@dataclass(frozen=True)
class CriticSplit:
    """Which columns of the critic input (B, N, C) are the shared context of the per-GD term:
    o[n]'s slot and position (columns 0..2) and everything after o[n] (phase, reference offsets,
    fingerprint); the per-GD columns of o[n] go to the GDs' own features instead."""

    obs_dim: int

    def context(self, cobs: torch.Tensor) -> torch.Tensor:
        return torch.cat([cobs[..., :3], cobs[..., self.obs_dim :]], dim=-1)

    def context_dim(self, critic_dim: int) -> int:
        return 3 + critic_dim - self.obs_dim
