"""How the learner asks its critic: Q on the mini-batch, Q' at the bootstrap slots, and the
subset the gating step pulls toward — one class per critic architecture (`train.critic_arch`).

* `FlatQ` (the paper's): one MLP over [critic input, ã] on every slot (B·N rows); its best
  U-subset is searched (all C(K, U) candidates when ≤ `gating_candidates`, else the current
  top-U and random one-swap neighbours, on at most `gating_rows` critic rows).
* `FactorisedQ` (ours): Q = V(c[n], θ[n]) + active[n]·Σ_k g at the period's decision slot
  (`marl_uav.training.factorised_critic`), the per-GD terms on B·P·K rows; its best U-subset is
  exact, the top-U of the per-GD marginal values, at every decision state.

Both take the learner's `UpdateInputs` (`marl_uav.training.learner`) and the joint action by
parts — θ (B, N), ẑ_ξ (B, P, K), ẑ_ω (B, P, K, W), the expert mask (B, P, K) — and return Q as
(G, B·N) for G critics.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from marl_uav.training.critics import Critics, assemble_action, candidate_sets
from marl_uav.training.factorised_critic import FactorisedCritic
from marl_uav.training.relax import hard_top_k

if TYPE_CHECKING:  # the learner holds these classes; they read its shapes and networks
    from marl_uav.training.collector import Exploration
    from marl_uav.training.learner import Learner, UpdateInputs


class FlatQ:
    """The flat critic(s) (one, or one per agent group for the decentralised ablation)."""

    def __init__(self, learner: Learner) -> None:
        self.l = learner
        self.candidates = candidate_sets(learner.k, learner.u, learner.cfg.gating_candidates)

    def q(
        self,
        critic: Critics,
        cobs_BNC: torch.Tensor,
        theta_BN: torch.Tensor,
        zx_BPK: torch.Tensor,
        zo_BPKW: torch.Tensor,
        mask_BPK: torch.Tensor,
        s: UpdateInputs,
    ) -> torch.Tensor:
        """(G, B·N) Q(o[n], [θ, ẑ_ξ, mask ⊙ ẑ_ω]) with the period's decision held over its slots."""
        l, ix = self.l, self.l.index
        b, n = theta_BN.shape
        bn = b * n
        a = assemble_action(
            l.head_features(theta_BN.reshape(bn)),
            ix.spread(zx_BPK).reshape(bn, l.k),
            ix.spread(zo_BPKW).reshape(bn, l.k, l.w),
            ix.spread(mask_BPK).reshape(bn, l.k),
            masked=l.masked,
        )
        return critic(cobs_BNC.reshape(bn, -1), a)

    def target_q(
        self,
        s: UpdateInputs,
        js: torch.Tensor,
        th_R: torch.Tensor,
        zx_BJK: torch.Tensor,
        zo_BJKW: torch.Tensor,
        xi_BJK: torch.Tensor,
    ) -> torch.Tensor:
        """(G, B, J) Q' at the bootstrap slots js with the target joint action."""
        l = self.l
        b, nj = zx_BJK.shape[:2]
        m = b * nj
        a1 = assemble_action(
            l.head_features(th_R),
            zx_BJK.reshape(m, l.k),
            zo_BJKW.reshape(m, l.k, l.w),
            xi_BJK.reshape(m, l.k),
            masked=l.masked,
        )
        return l.target_critics(s.cobs_BNC[:, js].reshape(m, -1), a1).view(-1, b, nj)

    def best_subsets(
        self, s: UpdateInputs, zx_logits_BPK: torch.Tensor, zo_logits: torch.Tensor, expl: Exploration
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(best U-hot (D, K), the gating logits there (D, K)) at the decision states the step
        scores: a random subset of the mini-batch's (actor-noise stream) within `gating_rows`."""
        l, ix = self.l, self.l.index
        cobs = s.cobs_now_BNC
        b = cobs.shape[0]
        k, w, p = l.k, l.w, ix.num_periods
        rows = ix.has_decision_P.repeat(b).nonzero().squeeze(1)
        c = len(self.candidates) if self.candidates is not None else l.cfg.gating_candidates
        keep = max(1, l.cfg.gating_rows // c)
        if len(rows) > keep:  # bound the cost at large K: score a random subset of the states
            rows = rows[torch.randperm(len(rows), generator=l.noise_gen)[:keep]].sort().values
        obs_d = cobs[:, ix.decision_P].reshape(b * p, -1)[rows]
        th_d = s.batch.theta_BN[:, ix.decision_P].reshape(b * p)[rows]
        zx_d = zx_logits_BPK.reshape(b * p, k)[rows]
        om_d = torch.softmax(zo_logits.detach().reshape(b * p, k, w)[rows] / expl.tau_omega, dim=-1)
        d = obs_d.shape[0]
        with torch.no_grad():
            if self.candidates is not None:
                cand = self.candidates.unsqueeze(1).expand(-1, d, -1)  # (C, D, K)
            else:
                cand = self._swap_candidates(zx_d.detach())
            head = l.head_features(th_d)
            assert isinstance(l.critics, Critics)
            q = l.critics.score_subsets(obs_d, head.view(d, -1), om_d, cand, masked=l.masked)
            best = cand[q.argmax(dim=0), torch.arange(d)]  # (D, K)
        return best, zx_d

    def _swap_candidates(self, zx_DK: torch.Tensor) -> torch.Tensor:
        """(C, D, K) the current top-U and C − 1 random one-swap neighbours of it (K large)."""
        l = self.l
        d, k = zx_DK.shape
        c = l.cfg.gating_candidates
        base = hard_top_k(zx_DK, l.u)
        r = torch.rand((2, c - 1, d, k), generator=l.noise_gen)
        drop = torch.nn.functional.one_hot((r[0] * base).argmax(dim=-1), k).float()
        add = torch.nn.functional.one_hot((r[1] * (1 - base)).argmax(dim=-1), k).float()
        return torch.cat([base.unsqueeze(0), base - drop + add])

    def score_subsets(
        self,
        cobs_DC: torch.Tensor,
        obs_DO: torch.Tensor,
        theta_D: torch.Tensor,
        zom_DKW: torch.Tensor,
        cand_CK: torch.Tensor,
    ) -> torch.Tensor:
        """(C, D) Σ_g Q_g at decision states for each candidate subset (ẑ_ξ = 1_S, ratio vectors
        zom masked by 1_S): the diagnostics' scorer."""
        l = self.l
        c, d = cand_CK.shape[0], obs_DO.shape[0]
        a = assemble_action(
            l.head_features(theta_D.repeat(c)),
            cand_CK.repeat_interleave(d, dim=0),
            zom_DKW.repeat(c, 1, 1),
            cand_CK.repeat_interleave(d, dim=0),
            masked=l.masked,
        )
        return l.critics(cobs_DC.repeat(c, 1), a).sum(dim=0).view(c, d)


class FactorisedQ:
    """The per-GD factorised critic (ours)."""

    def __init__(self, learner: Learner) -> None:
        self.l = learner

    def _head_RH(self, theta_R: torch.Tensor) -> torch.Tensor:
        """(R, H) the heading as the critic sees it, always 2-d."""
        h = self.l.head_features(theta_R)
        return h.unsqueeze(-1) if h.dim() == 1 else h

    def q(
        self,
        critic: FactorisedCritic,
        cobs_BNC: torch.Tensor,
        theta_BN: torch.Tensor,
        zx_BPK: torch.Tensor,
        zom_BPKW: torch.Tensor,
        mask_BPK: torch.Tensor,
        s: UpdateInputs,
    ) -> torch.Tensor:
        """(1, B·N) Q = V(c[n], θ[n]) + active[n]·Σ_k g at the period's decision slot — the
        per-GD terms on B·P·K rows, spread over the period's slots (`SlotIndex.spread`)."""
        l, ix = self.l, self.l.index
        assert s.gd_RKF is not None
        b, n = theta_BN.shape
        p, k, w = ix.num_periods, l.k, l.w
        head_BNH = self._head_RH(theta_BN.reshape(b * n)).view(b, n, -1)
        ctx = l.split.context(cobs_BNC[:, ix.decision_P]).reshape(b * p, -1)
        zom = zom_BPKW * mask_BPK.unsqueeze(-1) if l.masked else zom_BPKW
        g = critic.gd_terms(
            ctx,
            head_BNH[:, ix.decision_P].reshape(b * p, -1),
            s.gd_RKF,
            zx_BPK.reshape(b * p, k),
            zom.reshape(b * p, k, w),
        )
        v = critic.state_value(cobs_BNC.reshape(b * n, -1), head_BNH.reshape(b * n, -1)).view(b, n)
        return (v + ix.spread(g.sum(dim=-1).view(b, p))).view(1, b * n)

    def target_q(
        self,
        s: UpdateInputs,
        js: torch.Tensor,
        th1: torch.Tensor,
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
        l = self.l
        critic = l.target_critics
        assert isinstance(critic, FactorisedCritic) and s.gd_RKF is not None
        ix = l.index
        cobs_BNC = s.cobs_BNC
        b, nj = zx_BJK.shape[:2]
        k, w = l.k, l.w
        head_j = self._head_RH(th1).view(b, nj, -1)
        v = critic.state_value(cobs_BNC[:, js].reshape(b * nj, -1), head_j.reshape(b * nj, -1))
        live = (ix.active_N[js] > 0).nonzero().squeeze(1)  # columns of js whose g counts
        if len(live) == 0:
            return v.view(1, b, nj)
        ja = js[live]
        m = b * len(ja)
        per = ix.period_N[ja]
        dslot = ix.decision_P[per]
        head_stored = self._head_RH(s.batch.theta_BN[:, dslot].reshape(m)).view(b, len(ja), -1)
        head_dec = torch.where(ix.is_decision_N[ja].view(1, -1, 1), head_j[:, live], head_stored)
        gd = s.gd_RKF.view(b, ix.num_periods, k, -1)[:, per].reshape(m, k, -1)
        zo, xi = zo_BJKW[:, live], xi_BJK[:, live]
        zom = zo * xi.unsqueeze(-1) if l.masked else zo
        ctx = l.split.context(cobs_BNC[:, dslot]).reshape(m, -1)
        g = critic.gd_terms(ctx, head_dec.reshape(m, -1), gd, zx_BJK[:, live].reshape(m, k), zom.reshape(m, k, w))
        g_sum = torch.zeros(b, nj)
        g_sum[:, live] = g.sum(dim=-1).view(b, len(ja)) * ix.active_N[ja]
        return (v + g_sum.view(-1)).view(1, b, nj)

    def best_subsets(
        self, s: UpdateInputs, zx_logits_BPK: torch.Tensor, zo_logits: torch.Tensor, expl: Exploration
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(best U-hot (D, K), the gating logits there (D, K)) at *every* decision state of the
        mini-batch: the exact best U-subset is the top-U of the per-GD marginal values."""
        l, ix = self.l, self.l.index
        assert isinstance(l.critics, FactorisedCritic) and s.gd_RKF is not None
        b = s.cobs_now_BNC.shape[0]
        k, w, p = l.k, l.w, ix.num_periods
        rows = ix.has_decision_P.repeat(b).nonzero().squeeze(1)
        ctx = l.split.context(s.cobs_now_BNC[:, ix.decision_P]).reshape(b * p, -1)[rows]
        head = self._head_RH(s.batch.theta_BN[:, ix.decision_P].reshape(b * p))[rows]
        om = torch.softmax(zo_logits.detach().reshape(b * p, k, w)[rows] / expl.tau_omega, dim=-1)
        zx_d = zx_logits_BPK.reshape(b * p, k)[rows]
        with torch.no_grad():
            best = hard_top_k(l.critics.marginal_values(ctx, head, s.gd_RKF[rows], om, masked=l.masked), l.u)
        return best, zx_d

    def score_subsets(
        self,
        cobs_DC: torch.Tensor,
        obs_DO: torch.Tensor,
        theta_D: torch.Tensor,
        zom_DKW: torch.Tensor,
        cand_CK: torch.Tensor,
    ) -> torch.Tensor:
        """(C, D) the factorised critic's Q at decision states for each candidate subset (ẑ_ξ =
        1_S, ratio vectors zom masked by 1_S): the diagnostics' scorer."""
        l = self.l
        assert isinstance(l.critics, FactorisedCritic) and l.gd_geometry is not None
        d = obs_DO.shape[0]
        cand = cand_CK.unsqueeze(1).expand(-1, d, -1)
        return l.critics.score_subsets(
            cobs_DC,
            l.split.context(cobs_DC),
            self._head_RH(theta_D),
            l.gd_geometry.features(obs_DO),
            zom_DKW,
            cand,
            masked=l.masked,
        )
