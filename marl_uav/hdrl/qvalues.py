"""How a step asks its critic: Q on the mini-batch, Q' at the bootstrap slots, and the subset
the gating step pulls toward — one class per critic architecture (`train.nets.critic_arch`), each
owning its critic(s) and their targets; `Networks` is what a step reads of the networks.

* `FlatQ` (the paper's): one MLP over [critic input, ã] on every slot (B·N rows); its best
  U-subset is searched (all C(K, U) candidates when ≤ `gating_candidates`, else the current
  top-U and random one-swap neighbours, on at most `gating_rows` critic rows).
* `FactorisedQ` (ours): Q = V(c[n], θ[n]) + active[n]·Σ_k g at the period's decision slot
  (`marl_uav.hdrl.factorised_critic`), the per-GD terms on B·P·K rows; its best U-subset is
  exact, the top-U of the per-GD marginal values, at every decision state.

Both read the run's `UpdateContext` and the mini-batch's `UpdateInputs`, take the joint action by
parts — θ (B, N), ẑ_ξ (B, P, K), ẑ_ω (B, P, K, W), the expert mask (B, P, K) — and return Q as
(G, B·N) for G critics.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from agents.learned import Exploration
from agents.policy import Policy
from marl_uav.hdrl.context import UpdateContext, UpdateInputs
from marl_uav.hdrl.critics import Critics, assemble_action, candidate_sets, frozen_copy
from marl_uav.hdrl.factorised_critic import FactorisedCritic
from marl_uav.hdrl.relax import hard_top_k


class FlatQ:
    """The flat critic(s) (one, or one per agent group for the decentralised ablation) and their targets."""

    def __init__(self, critics: Critics, candidates: torch.Tensor | None) -> None:
        self.critics = critics
        self.target_critics = frozen_copy(critics)
        self.candidates = candidates
        """(C, K) every U-subset when there are few enough (`candidate_sets`), else None."""

    @classmethod
    def of(cls, critics: Critics, num_gds: int, u: int, gating_candidates: int) -> FlatQ:
        return cls(critics, candidate_sets(num_gds, u, gating_candidates))

    @property
    def num_critics(self) -> int:
        return self.critics.num_critics

    def q(
        self,
        ctx: UpdateContext,
        s: UpdateInputs,
        cobs_BNC: torch.Tensor,
        theta_BN: torch.Tensor,
        zx_BPK: torch.Tensor,
        zo_BPKW: torch.Tensor,
        mask_BPK: torch.Tensor,
    ) -> torch.Tensor:
        """(G, B·N) Q(o[n], [θ, ẑ_ξ, mask ⊙ ẑ_ω]) with the period's decision held over its slots."""
        ix = ctx.index
        b, n = theta_BN.shape
        bn = b * n
        a = assemble_action(
            ctx.path.head_features(theta_BN.reshape(bn)),
            ix.spread(zx_BPK).reshape(bn, ctx.k),
            ix.spread(zo_BPKW).reshape(bn, ctx.k, ctx.w),
            ix.spread(mask_BPK).reshape(bn, ctx.k),
            masked=ctx.masked,
        )
        return self.critics(cobs_BNC.reshape(bn, -1), a)

    def target_q(
        self,
        ctx: UpdateContext,
        s: UpdateInputs,
        js: torch.Tensor,
        th_R: torch.Tensor,
        zx_BJK: torch.Tensor,
        zo_BJKW: torch.Tensor,
        xi_BJK: torch.Tensor,
    ) -> torch.Tensor:
        """(G, B, J) Q' at the bootstrap slots js with the target joint action."""
        b, nj = zx_BJK.shape[:2]
        m = b * nj
        a1 = assemble_action(
            ctx.path.head_features(th_R),
            zx_BJK.reshape(m, ctx.k),
            zo_BJKW.reshape(m, ctx.k, ctx.w),
            xi_BJK.reshape(m, ctx.k),
            masked=ctx.masked,
        )
        return self.target_critics(s.cobs_BNC[:, js].reshape(m, -1), a1).view(-1, b, nj)

    def best_subsets(
        self,
        ctx: UpdateContext,
        s: UpdateInputs,
        zx_logits_BPK: torch.Tensor,
        zo_logits: torch.Tensor,
        expl: Exploration,
        noise: torch.Generator,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(best U-hot (D, K), the gating logits there (D, K)) at the decision states the step
        scores: a random subset of the mini-batch's (from `noise`, the actor-noise stream) within
        `gating_rows`."""
        ix = ctx.index
        cobs = s.cobs_now_BNC
        b = cobs.shape[0]
        k, w, p = ctx.k, ctx.w, ix.num_periods
        rows = ix.has_decision_P.repeat(b).nonzero().squeeze(1)
        c = len(self.candidates) if self.candidates is not None else ctx.gating_candidates
        keep = max(1, ctx.gating_rows // c)
        if len(rows) > keep:  # bound the cost at large K: score a random subset of the states
            rows = rows[torch.randperm(len(rows), generator=noise)[:keep]].sort().values
        obs_d = cobs[:, ix.decision_P].reshape(b * p, -1)[rows]
        th_d = s.batch.theta_BN[:, ix.decision_P].reshape(b * p)[rows]
        zx_d = zx_logits_BPK.reshape(b * p, k)[rows]
        om_d = torch.softmax(zo_logits.detach().reshape(b * p, k, w)[rows] / expl.tau_omega, dim=-1)
        d = obs_d.shape[0]
        with torch.no_grad():
            if self.candidates is not None:
                cand = self.candidates.unsqueeze(1).expand(-1, d, -1)  # (C, D, K)
            else:
                cand = self._swap_candidates(ctx, zx_d.detach(), noise)
            head = ctx.path.head_features(th_d)
            q = self.critics.score_subsets(obs_d, head.view(d, -1), om_d, cand, masked=ctx.masked)
            best = cand[q.argmax(dim=0), torch.arange(d)]  # (D, K)
        return best, zx_d

    def _swap_candidates(self, ctx: UpdateContext, zx_DK: torch.Tensor, noise: torch.Generator) -> torch.Tensor:
        """(C, D, K) the current top-U and C − 1 random one-swap neighbours of it (K large)."""
        d, k = zx_DK.shape
        c = ctx.gating_candidates
        base = hard_top_k(zx_DK, ctx.u)
        r = torch.rand((2, c - 1, d, k), generator=noise)
        drop = torch.nn.functional.one_hot((r[0] * base).argmax(dim=-1), k).float()
        add = torch.nn.functional.one_hot((r[1] * (1 - base)).argmax(dim=-1), k).float()
        return torch.cat([base.unsqueeze(0), base - drop + add])

    def score_subsets(
        self,
        ctx: UpdateContext,
        cobs_DC: torch.Tensor,
        obs_DO: torch.Tensor,
        theta_D: torch.Tensor,
        zom_DKW: torch.Tensor,
        cand_CK: torch.Tensor,
    ) -> torch.Tensor:
        """(C, D) Σ_g Q_g at decision states for each candidate subset (ẑ_ξ = 1_S, ratio vectors
        zom masked by 1_S): the diagnostics' scorer."""
        c, d = cand_CK.shape[0], obs_DO.shape[0]
        a = assemble_action(
            ctx.path.head_features(theta_D.repeat(c)),
            cand_CK.repeat_interleave(d, dim=0),
            zom_DKW.repeat(c, 1, 1),
            cand_CK.repeat_interleave(d, dim=0),
            masked=ctx.masked,
        )
        return self.critics(cobs_DC.repeat(c, 1), a).sum(dim=0).view(c, d)


def _head_RH(ctx: UpdateContext, theta_R: torch.Tensor) -> torch.Tensor:
    """(R, H) the heading as the critic sees it, always 2-d."""
    h = ctx.path.head_features(theta_R)
    return h.unsqueeze(-1) if h.dim() == 1 else h


class FactorisedQ:
    """The per-GD factorised critic (ours) and its target."""

    def __init__(self, critics: FactorisedCritic) -> None:
        self.critics = critics
        self.target_critics = frozen_copy(critics)

    @property
    def num_critics(self) -> int:
        return self.critics.num_critics

    def q(
        self,
        ctx: UpdateContext,
        s: UpdateInputs,
        cobs_BNC: torch.Tensor,
        theta_BN: torch.Tensor,
        zx_BPK: torch.Tensor,
        zom_BPKW: torch.Tensor,
        mask_BPK: torch.Tensor,
    ) -> torch.Tensor:
        """(1, B·N) Q = V(c[n], θ[n]) + active[n]·Σ_k g at the period's decision slot — the
        per-GD terms on B·P·K rows, spread over the period's slots (`SlotIndex.spread`)."""
        ix = ctx.index
        assert s.gd_RKF is not None
        b, n = theta_BN.shape
        p, k, w = ix.num_periods, ctx.k, ctx.w
        head_BNH = _head_RH(ctx, theta_BN.reshape(b * n)).view(b, n, -1)
        c_RC = ctx.split.context(cobs_BNC[:, ix.decision_P]).reshape(b * p, -1)
        zom = zom_BPKW * mask_BPK.unsqueeze(-1) if ctx.masked else zom_BPKW
        g = self.critics.gd_terms(
            c_RC,
            head_BNH[:, ix.decision_P].reshape(b * p, -1),
            s.gd_RKF,
            zx_BPK.reshape(b * p, k),
            zom.reshape(b * p, k, w),
        )
        v = self.critics.state_value(cobs_BNC.reshape(b * n, -1), head_BNH.reshape(b * n, -1)).view(b, n)
        return (v + ix.spread(g.sum(dim=-1).view(b, p))).view(1, b * n)

    def target_q(
        self,
        ctx: UpdateContext,
        s: UpdateInputs,
        js: torch.Tensor,
        th_R: torch.Tensor,
        zx_BJK: torch.Tensor,
        zo_BJKW: torch.Tensor,
        xi_BJK: torch.Tensor,
    ) -> torch.Tensor:
        """(1, B, J) the target critic's Q at the bootstrap slots js with the target joint action:
        the per-GD terms at the decision slot of js's period, with the heading there — the
        target UAV actor's where js is that decision slot, else the stored one.

        The per-GD terms are evaluated only at the bootstrap slots where they count (active:
        at/after their period's decision; elsewhere they are multiplied by 0 — with period
        targets and N_local ≥ 1 that is every bootstrap slot, a period's first slot, so g is
        not evaluated at all), and the GDs' features at the decision slots are the update's own
        (`UpdateInputs.gd_RKF`): the same values as recomputing them."""
        critic = self.target_critics
        assert s.gd_RKF is not None
        ix = ctx.index
        cobs_BNC = s.cobs_BNC
        b, nj = zx_BJK.shape[:2]
        k, w = ctx.k, ctx.w
        head_j = _head_RH(ctx, th_R).view(b, nj, -1)
        v = critic.state_value(cobs_BNC[:, js].reshape(b * nj, -1), head_j.reshape(b * nj, -1))
        live = (ix.active_N[js] > 0).nonzero().squeeze(1)  # columns of js whose g counts
        if len(live) == 0:
            return v.view(1, b, nj)
        ja = js[live]
        m = b * len(ja)
        per = ix.period_N[ja]
        dslot = ix.decision_P[per]
        head_stored = _head_RH(ctx, s.batch.theta_BN[:, dslot].reshape(m)).view(b, len(ja), -1)
        head_dec = torch.where(ix.is_decision_N[ja].view(1, -1, 1), head_j[:, live], head_stored)
        gd = s.gd_RKF.view(b, ix.num_periods, k, -1)[:, per].reshape(m, k, -1)
        zo, xi = zo_BJKW[:, live], xi_BJK[:, live]
        zom = zo * xi.unsqueeze(-1) if ctx.masked else zo
        c_RC = ctx.split.context(cobs_BNC[:, dslot]).reshape(m, -1)
        g = critic.gd_terms(c_RC, head_dec.reshape(m, -1), gd, zx_BJK[:, live].reshape(m, k), zom.reshape(m, k, w))
        g_sum = torch.zeros(b, nj)
        g_sum[:, live] = g.sum(dim=-1).view(b, len(ja)) * ix.active_N[ja]
        return (v + g_sum.view(-1)).view(1, b, nj)

    def best_subsets(
        self,
        ctx: UpdateContext,
        s: UpdateInputs,
        zx_logits_BPK: torch.Tensor,
        zo_logits: torch.Tensor,
        expl: Exploration,
        noise: torch.Generator,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(best U-hot (D, K), the gating logits there (D, K)) at *every* decision state of the
        mini-batch: the exact best U-subset is the top-U of the per-GD marginal values (no
        random draw: `noise` is left as it is)."""
        ix = ctx.index
        assert s.gd_RKF is not None
        b = s.cobs_now_BNC.shape[0]
        k, w, p = ctx.k, ctx.w, ix.num_periods
        rows = ix.has_decision_P.repeat(b).nonzero().squeeze(1)
        c_RC = ctx.split.context(s.cobs_now_BNC[:, ix.decision_P]).reshape(b * p, -1)[rows]
        head = _head_RH(ctx, s.batch.theta_BN[:, ix.decision_P].reshape(b * p))[rows]
        om = torch.softmax(zo_logits.detach().reshape(b * p, k, w)[rows] / expl.tau_omega, dim=-1)
        zx_d = zx_logits_BPK.reshape(b * p, k)[rows]
        with torch.no_grad():
            best = hard_top_k(self.critics.marginal_values(c_RC, head, s.gd_RKF[rows], om, masked=ctx.masked), ctx.u)
        return best, zx_d

    def score_subsets(
        self,
        ctx: UpdateContext,
        cobs_DC: torch.Tensor,
        obs_DO: torch.Tensor,
        theta_D: torch.Tensor,
        zom_DKW: torch.Tensor,
        cand_CK: torch.Tensor,
    ) -> torch.Tensor:
        """(C, D) the factorised critic's Q at decision states for each candidate subset (ẑ_ξ =
        1_S, ratio vectors zom masked by 1_S): the diagnostics' scorer."""
        assert ctx.gd_geometry is not None
        d = obs_DO.shape[0]
        cand = cand_CK.unsqueeze(1).expand(-1, d, -1)
        return self.critics.score_subsets(
            cobs_DC,
            ctx.split.context(cobs_DC),
            _head_RH(ctx, theta_D),
            ctx.gd_geometry.features(obs_DO),
            zom_DKW,
            cand,
            masked=ctx.masked,
        )


@dataclass(frozen=True, eq=False)
class Networks:
    """The networks an update trains or reads (the policy's are trained in place): the acting
    networks, the Q-function (the critic(s) and their targets), the target actors, and the
    generator of the actor loss's Gumbel noise."""

    policy: Policy
    q: FlatQ | FactorisedQ
    target_uav: nn.Module | None
    target_inference: nn.Module | None
    noise: torch.Generator
