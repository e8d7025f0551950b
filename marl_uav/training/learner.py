"""The HDRL-MoE learner (paper §IV-D, Algorithm 1): networks, targets, optimisers, one update.

`update(batch, ...) -> UpdateStats` on a mini-batch of whole episodes (B episodes × N slots).
The bullets below are the paper's update path (`configs/train/paper_update.yaml`); the default
`train.*` switches fix and extend it (docs/training.md, "The update path"): consistent masks in
the actor loss and the target (`target_decision`, `live_decision`), the phase, reference offsets
and a fingerprint in the critic input (`critic_inputs`), period-aligned targets (`SlotIndex`),
the local-answer baseline and re-timed deviation (`rewards`), a relaxed top-U
(`agents.networks.relaxed_top_k`), the critic-guided gating step (`_gating_step`, candidates
scored by `Critics.score_subsets`) and the residual UAV actor's penalty.

* stored joint action ã[n] = [θ[n], ẑ_ξ, ξ ⊙ ẑ_ω] with the period's decision vectors held from
  its decision slot to its end and zeros before the decision (`ObsLayout`-free: the schedule's
  static index arrays spread per-period tensors over slots);
* critic: y[n] = r[n] + γ·Q'(o[n+1], â[n+1]) with â from the target actors — θ' from the target
  UAV actor at the UAV observation of n+1, the inference part softmax(z'/τ) of the target
  inference actor at the decision observation of n+1's period, masked by the stored ξ of that
  period (zeros before its decision); at the last slot y = r (terminal); loss = MSE;
* actors: maximise Q(o[n], ã_live[n]) where θ comes from the live UAV actor and the inference
  part from a fresh Gumbel-softmax sample of the live inference actor at the period's decision
  observation, masked by the *stored* hard ξ — masked gradient propagation: an expert whose GD
  was not selected in a sample gets exactly zero gradient from it;
* soft target updates with τ_a, τ_c.

Rewards are recomputed here as r = r_inf − λ·dev_km² with the λ passed in (fixed or Lagrangian).
Teams (`train.team`): a monolithic inference network has no mask; a heuristic heading means no
UAV actor (θ is the stored heading, also at n+1); a heuristic router (experts) puts the stored
one-hots of its hard decisions in place of ẑ_ξ (ẑ_ω), so the critic sees what acted and the
other half of the MoE learns alone (masked by the stored ξ as always); with both heuristic there
is no inference actor; `critics: decentralised` has one critic per group.
"""

from __future__ import annotations

import copy
import itertools
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from agents.equivariant import EquivariantMoE
from agents.networks import (
    HEADING_DIMS,
    Critics,
    InferenceActor,
    MoEInference,
    MonolithicInference,
    ReferenceFrame,
    UAVActor,
    assemble_action,
    gumbel_softmax,
    hard_top_k,
    heading_features,
    relaxed_top_k,
    soft_update,
)
from marl_uav.sim.rng import stream
from marl_uav.sim.schedule import Schedule
from marl_uav.training.collector import Exploration
from marl_uav.training.config import TrainConfig
from marl_uav.training.factorised_critic import CriticSplit, FactorisedCritic, GDGeometry


@dataclass(frozen=True)
class UpdateStats:
    critic_loss: float
    actor_loss: float
    q_mean: float
    target_mean: float
    td_error: float = float("nan")
    """mean |Q − y| over the mini-batch's slots."""
    gating_loss: float = float("nan")
    """The critic-guided gating cross-entropy (0 when off)."""
    q0_mean: float = float("nan")
    """Q at the first slot (summed over critics), to hold against `return0_mean`."""
    return0_mean: float = float("nan")
    """The mini-batch episodes' Monte-Carlo return Σ_n r[n] (the reward the critic learns)."""

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def torch_seed(seed: int, name: str) -> int:
    return int(stream(seed, name).integers(0, 2**63 - 1))


class SlotIndex:
    """Static index arrays from the schedule: slot → period, slot active (at/after its period's
    decision), period → decision slot (0 for a period without one; it is never active), the
    slot's phase within its period, and the bootstrap slot of each target."""

    def __init__(self, schedule: Schedule, *, gamma: float, target: str) -> None:
        n, p = schedule.num_slots, schedule.num_periods
        per = np.array([schedule.period_of(i) for i in range(n)])
        dec = np.array([schedule.decision_slot(j) if schedule.decision_slot(j) is not None else 0 for j in range(p)])
        active = np.array(
            [
                schedule.decision_slot(per[i]) is not None and i >= schedule.decision_slot(per[i])  # type: ignore[operator]
                for i in range(n)
            ]
        )
        self.period_N = torch.from_numpy(per).long()
        self.active_N = torch.from_numpy(active.astype(np.float32))
        self.decision_P = torch.from_numpy(dec).long()
        self.has_decision_P = torch.tensor([schedule.decision_slot(j) is not None for j in range(p)])
        self.is_decision_N = torch.from_numpy(schedule.is_decision_N.copy())
        phase = np.array([i - schedule.period_start(per[i]) for i in range(n)])
        self.phase_NS = torch.from_numpy((phase[:, None] == np.arange(schedule.n_sync)).astype(np.float32))
        self.num_slots, self.num_periods = n, p
        # Targets: slot n sums its rewards up to (excluding) nxt[n] and bootstraps there (none
        # when nxt[n] = N): one_step nxt = n + 1; period nxt = the next period's first slot.
        if target == "period":
            nxt = np.array([schedule.period_end(per[i]) + 1 for i in range(n)])
        else:
            nxt = np.arange(1, n + 1)
        self.boot_slots = np.unique(nxt[nxt < n])
        """The slots whose target Q' is needed (sorted)."""
        # Column of nxt[n] among boot_slots (any valid column where there is no bootstrap).
        col = np.minimum(np.searchsorted(self.boot_slots, nxt), max(len(self.boot_slots) - 1, 0))
        self.boot_col_N = torch.from_numpy(col).long()
        self.boot_weight_N = torch.from_numpy(np.where(nxt < n, gamma ** (nxt - np.arange(n)), 0.0).astype(np.float32))
        g = np.zeros((n, n), dtype=np.float32)
        for i in range(n):
            g[i, i : nxt[i]] = gamma ** np.arange(nxt[i] - i)
        self.reward_sum_NN = torch.from_numpy(g)
        """y's reward part: R = r @ G.T, G[n, i] = γ^(i−n) for n ≤ i < nxt[n]."""

    def spread(self, x_BP: torch.Tensor) -> torch.Tensor:
        """(B, P, ...) per-period values → (B, N, ...) per slot, zero before each decision."""
        out = x_BP[:, self.period_N]
        return out * self.active_N.view(1, -1, *([1] * (out.dim() - 2)))


def candidate_sets(num_gds: int, u: int, limit: int) -> torch.Tensor | None:
    """(C, K) every U-subset as a 0/1 matrix when C(K, U) ≤ limit, else None."""
    if math.comb(num_gds, u) > limit:
        return None
    rows = [[1.0 if j in c else 0.0 for j in range(num_gds)] for c in itertools.combinations(range(num_gds), u)]
    return torch.tensor(rows)


class Learner:
    """Networks, targets and optimisers of one method; `update` is one gradient step."""

    def __init__(
        self,
        cfg: TrainConfig,
        *,
        schedule: Schedule,
        obs_dim: int,
        critic_obs_dim: int,
        num_gds: int,
        num_ratios: int,
        max_offload: int,
        frame: ReferenceFrame | None,
        gd_geometry: GDGeometry | None = None,
        ratio_fractions: tuple[float, ...] | None = None,
    ) -> None:
        self.cfg = cfg
        if cfg.expert_mask == "outlook" and ratio_fractions is None:
            raise ValueError("train.expert_mask = outlook needs the scenario's ratios (ratio_fractions)")
        self.index = SlotIndex(schedule, gamma=cfg.gamma, target=cfg.critic_target)
        self.k, self.w = num_gds, num_ratios
        self.u = max_offload
        uav_dim = obs_dim + 2 * num_gds
        self.heading_dim = HEADING_DIMS[cfg.heading_encoding]
        critic_in = (
            critic_obs_dim
            + (schedule.n_sync if cfg.critic_phase else 0)
            + (4 if cfg.critic_reference else 0)
            + (1 if cfg.critic_fingerprint else 0)
        )
        if cfg.critic_reference and frame is None:
            raise ValueError("train.critic_reference needs the scenario's reference frame")
        self.frame = frame
        if cfg.heading_head == "residual" and cfg.learns_heading and frame is None:
            raise ValueError("train.heading_head = residual needs the scenario's reference frame")
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(torch_seed(cfg.seed, "init"))
            self.uav: UAVActor | None = (
                UAVActor(uav_dim, cfg.actor_hidden, frame if cfg.heading_head == "residual" else None)
                if cfg.learns_heading
                else None
            )
            self.inference: InferenceActor | None = None
            if cfg.learns_inference and cfg.monolithic:
                self.inference = MonolithicInference(obs_dim, cfg.actor_hidden, num_gds, num_ratios)
            elif cfg.learns_inference and cfg.actor_arch == "equivariant":
                self.inference = EquivariantMoE(
                    obs_dim,
                    cfg.actor_hidden,
                    num_gds,
                    num_ratios,
                    cfg.expert_hidden,
                    ratio_fractions=ratio_fractions if cfg.expert_mask == "outlook" else None,
                )
            elif cfg.learns_inference:
                self.inference = MoEInference(obs_dim, cfg.actor_hidden, num_gds, num_ratios, cfg.expert_hidden)
            self.factorised = cfg.critic_arch == "factorised"
            self.split = CriticSplit(obs_dim)
            self.gd_geometry = gd_geometry
            self.critics: Critics | FactorisedCritic
            if self.factorised:
                if gd_geometry is None:
                    raise ValueError("train.critic_arch = factorised needs the scenario's GD geometry")
                self.critics = FactorisedCritic(
                    critic_in,
                    self.split.context_dim(critic_in),
                    num_ratios,
                    cfg.critic_hidden,
                    cfg.critic_gd_hidden,
                    self.heading_dim,
                    gd_geometry.feature_width,
                )
            else:
                self.critics = Critics(
                    critic_in,
                    cfg.critic_hidden,
                    num_gds,
                    num_ratios,
                    decentralised=cfg.decentralised_critics,
                    heading_dim=self.heading_dim,
                )
        self.masked = not cfg.monolithic
        self.target_uav = copy.deepcopy(self.uav)
        self.target_inference = copy.deepcopy(self.inference)
        self.target_critics = copy.deepcopy(self.critics)
        for t in (self.target_uav, self.target_inference, self.target_critics):
            if t is not None:
                t.requires_grad_(False)
        self.actor_params = [p for m in (self.uav, self.inference) if m is not None for p in m.parameters()]
        self.actor_opt = torch.optim.Adam(self.actor_params, lr=cfg.lr_actor) if self.actor_params else None
        self.critic_opt = torch.optim.Adam(self.critics.parameters(), lr=cfg.lr_critic)
        self.noise_gen = torch.Generator().manual_seed(torch_seed(cfg.seed, "actor_noise"))
        self.candidates = candidate_sets(num_gds, self.u, cfg.gating_candidates)
        self.updates = 0

    # -- pieces of an update -----------------------------------------------------------------------
    def _gumbel(self, shape: tuple[int, ...]) -> torch.Tensor:
        u = torch.rand(shape, generator=self.noise_gen).clamp_(1e-10, 1.0 - 1e-7)
        return -torch.log(-torch.log(u))

    def _relax_xi(self, scores: torch.Tensor, tau: float) -> torch.Tensor:
        """ẑ_ξ from (perturbed) gating scores: one softmax (paper) or the relaxed top-U."""
        if self.cfg.relaxation == "relaxed_topk":
            return relaxed_top_k(scores, self.u, tau)
        return torch.softmax(scores / tau, dim=-1)

    def head_features(self, theta: torch.Tensor) -> torch.Tensor:
        """θ as the critic sees it (`train.heading_encoding`)."""
        return heading_features(theta, self.cfg.heading_encoding) if self.cfg.heading_encoding != "angle" else theta

    def critic_inputs(self, batch: dict[str, torch.Tensor], progress: float | None = None) -> torch.Tensor:
        """(B, N, C) what the critic sees beside ã: o[n] (or the state), then the phase one-hot,
        the reference offsets and the fingerprint where configured — the stored one, or
        `progress` (the current one, for scoring the actors)."""
        cobs = batch["critic_obs"] if "critic_obs" in batch else batch["obs"]
        parts = [cobs]
        b, n = cobs.shape[:2]
        if self.cfg.critic_phase:
            parts.append(self.index.phase_NS.unsqueeze(0).expand(b, -1, -1))
        if self.cfg.critic_reference:
            assert self.frame is not None
            o = batch["obs"].reshape(b * n, -1).numpy()
            parts.append(torch.from_numpy(self.frame.features_np(o, (0, 1))).view(b, n, 4))
        if self.cfg.critic_fingerprint:
            fp = batch["fingerprint"] if progress is None else torch.full((b, 1), float(progress))
            parts.append(fp.view(b, 1, 1).expand(b, n, 1))
        return parts[0] if len(parts) == 1 else torch.cat(parts, dim=-1)

    def rewards(self, batch: dict[str, torch.Tensor], lam: float) -> torch.Tensor:
        """(B, N) the reward the critic learns (with the baseline subtracted and the deviation
        re-timed when configured)."""
        r_inf = batch["r_inf"]
        if self.cfg.reward_baseline == "local":
            r_inf = r_inf - batch["r_local"]
        dev = batch["dev_km2"]
        if self.cfg.deviation_timing == "next":
            dev = torch.cat([dev[:, 1:], torch.zeros_like(dev[:, :1])], dim=1)
            dev[:, 0] += batch["dev_km2"][:, 0]
        return r_inf - lam * dev

    def _targets(
        self,
        batch: dict[str, torch.Tensor],
        r: torch.Tensor,
        cobs: torch.Tensor,
        expl: Exploration,
        gd_dec: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """(G, B·N) critic targets y = R[n] + γ^h·Q'(o[nxt], â[nxt]) (no gradient): R the rewards
        from n up to nxt = n + 1 (`one_step`) or the next period's start (`period`); no bootstrap
        past the mission's end. With one_step and G = I this is, operation for operation, the
        paper's y = r + γ·Q' (bit-identical runs)."""
        ix = self.index
        uav_obs, theta = batch["uav_obs"], batch["theta"]
        b, n = theta.shape
        k, w = self.k, self.w
        js = torch.from_numpy(ix.boot_slots).long()
        nj = len(js)
        if nj:
            m = b * nj
            if self.target_uav is not None:
                th1 = self.target_uav(uav_obs[:, js].reshape(m, -1))
            else:
                th1 = theta[:, js].reshape(m)
            zx_j, zo_j, xi_j = self.target_decision(batch, js, expl)
            if self.factorised:
                q1 = self._factorised_target(batch, cobs, js, th1, zx_j, zo_j, xi_j, gd_dec).view(1, b, nj)
            else:
                a1 = assemble_action(
                    self.head_features(th1),
                    zx_j.reshape(m, k),
                    zo_j.reshape(m, k, w),
                    xi_j.reshape(m, k),
                    masked=self.masked,
                )
                q1 = self.target_critics(cobs[:, js].reshape(m, -1), a1).view(-1, b, nj)
            boot = q1[:, :, ix.boot_col_N] * ix.boot_weight_N
        else:
            boot = torch.zeros((self.critics.num_critics, b, n))
        y = (r @ ix.reward_sum_NN.T).unsqueeze(0) + boot
        return y.reshape(-1, b * n)

    def target_decision(
        self, batch: dict[str, torch.Tensor], js: torch.Tensor, expl: Exploration
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(ẑ_ξ, ẑ_ω, ξ) of the target joint action at the bootstrap slots `js`: (B, J, K),
        (B, J, K, W), (B, J, K); zeros before a period's decision."""
        ix = self.index
        zx, zo, xi = batch["zxi"], batch["zom"], batch["xi"]
        held = ix.spread(zx)[:, js], ix.spread(zo)[:, js], ix.spread(xi)[:, js]
        if self.target_inference is None:  # heuristic inference: its executed decision
            return held
        if self.cfg.consistent_decisions and not bool(ix.is_decision_N[js].any()):
            return held  # no bootstrap slot is a decision slot (period targets): nothing to decide
        b, p, k, w = xi.shape[0], ix.num_periods, self.k, self.w
        tzx, tzo = self.target_inference(batch["obs"][:, ix.decision_P].reshape(b * p, -1))
        t_xi = self._relax_xi(tzx, expl.tau_xi).view(b, p, k)
        t_om = torch.softmax(tzo / expl.tau_omega, dim=-1).view(b, p, k, w)
        t_xi, t_om = self._heuristic_parts(batch, t_xi, t_om)
        if not self.cfg.consistent_decisions:  # paper code: the target's ẑ with the stored ξ
            return ix.spread(t_xi)[:, js], ix.spread(t_om)[:, js], ix.spread(xi)[:, js]
        # The target actor decides only at a decision slot (with its own hard top-U, or the
        # heuristic router's stored choice); the period's later slots hold the executed decision.
        t_sel = hard_top_k(tzx, self.u).view(b, p, k) if self.cfg.team.learns_router else xi
        d = ix.is_decision_N[js].view(1, -1, 1)
        return (
            torch.where(d, ix.spread(t_xi)[:, js], held[0]),
            torch.where(d.unsqueeze(-1), ix.spread(t_om)[:, js], held[1]),
            torch.where(d, ix.spread(t_sel)[:, js], held[2]),
        )

    def live_decision(
        self,
        zx_logits: torch.Tensor,
        zo_logits: torch.Tensor,
        gx: torch.Tensor,
        go: torch.Tensor,
        batch: dict[str, torch.Tensor],
        expl: Exploration,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The actor loss's relaxed decision from a fresh Gumbel sample (gx, go): ẑ_ξ (B·P, K),
        ẑ_ω (B·P, K, W) and the expert mask (B·P, K) — the sample's own hard top-U
        (`consistent_decisions`) or the stored ξ (paper, or a heuristic router's choice). A
        heuristic part's stored one-hots replace the network's relaxed vector
        (`_heuristic_parts`)."""
        stored_xi = batch["xi"]
        zx = self._relax_xi(zx_logits + gx, expl.tau_xi)
        zo = gumbel_softmax(zo_logits, expl.tau_omega, go)
        zx, zo = self._heuristic_parts(batch, zx.view(stored_xi.shape), zo.view(*stored_xi.shape, self.w))
        zx, zo = zx.reshape(-1, self.k), zo.reshape(-1, self.k, self.w)
        if self.cfg.consistent_decisions and self.masked and self.cfg.team.learns_router:
            mask = hard_top_k((zx_logits + gx).detach(), self.u)
        else:
            mask = stored_xi.reshape(zx.shape)
        if self.masked and self.cfg.gating_gradient == "straight_through":
            # Forward value = the hard ξ (experts stay masked); backward also reaches the gating
            # through the mask: ∂Q/∂ξ_k = Σ_j ∂Q/∂(ξẑ_ω)_kj · ẑ_ω,kj.
            mask = mask + zx - zx.detach()
        return zx, zo, mask

    def _gating_step(
        self, cobs: torch.Tensor, theta_B: torch.Tensor, zx: torch.Tensor, zo: torch.Tensor, expl: Exploration
    ) -> torch.Tensor:
        """Critic-guided gating loss at the mini-batch's decision states (see `train.gating_step`)."""
        ix = self.index
        b = cobs.shape[0]
        k, w, p = self.k, self.w, ix.num_periods
        rows = ix.has_decision_P.repeat(b).nonzero().squeeze(1)
        c = len(self.candidates) if self.candidates is not None else self.cfg.gating_candidates
        keep = max(1, self.cfg.gating_rows // c)
        if len(rows) > keep:  # bound the cost at large K: score a random subset of the states
            rows = rows[torch.randperm(len(rows), generator=self.noise_gen)[:keep]].sort().values
        obs_d = cobs[:, ix.decision_P].reshape(b * p, -1)[rows]
        th_d = theta_B[:, ix.decision_P].reshape(b * p)[rows]
        zx_d = zx.reshape(b * p, k)[rows]
        om_d = torch.softmax(zo.detach().reshape(b * p, k, w)[rows] / expl.tau_omega, dim=-1)
        d = obs_d.shape[0]
        with torch.no_grad():
            if self.candidates is not None:
                cand = self.candidates.unsqueeze(1).expand(-1, d, -1)  # (C, D, K)
            else:
                cand = self._swap_candidates(zx_d.detach())
            head = self.head_features(th_d)
            assert isinstance(self.critics, Critics)
            q = self.critics.score_subsets(obs_d, head.view(d, -1), om_d, cand, masked=self.masked)
            best = cand[q.argmax(dim=0), torch.arange(d)]  # (D, K)
        return -(best * torch.log_softmax(zx_d, dim=-1)).sum(dim=-1).mean()

    # -- the factorised critic (train.critic_arch = factorised) -----------------------------------
    def _head_RH(self, theta_R: torch.Tensor) -> torch.Tensor:
        """(R, H) the heading as the critic sees it, always 2-d."""
        h = self.head_features(theta_R)
        return h.unsqueeze(-1) if h.dim() == 1 else h

    def decision_gd_features(self, obs_BND: torch.Tensor) -> torch.Tensor:
        """(B·P, K, F) the GDs' own features at each period's decision slot."""
        assert self.gd_geometry is not None
        b = obs_BND.shape[0]
        return self.gd_geometry.features(obs_BND[:, self.index.decision_P].reshape(b * self.index.num_periods, -1))

    def _factorised_q(
        self,
        cobs_BNC: torch.Tensor,
        theta_BN: torch.Tensor,
        zx_BPK: torch.Tensor,
        zom_BPKW: torch.Tensor,
        mask_BPK: torch.Tensor,
        gd_RKF: torch.Tensor,
    ) -> torch.Tensor:
        """(1, B·N) Q = V(c[n], θ[n]) + active[n]·Σ_k g at the period's decision slot — the
        per-GD terms on B·P·K rows, spread over the period's slots (`SlotIndex.spread`)."""
        assert isinstance(self.critics, FactorisedCritic)
        ix = self.index
        b, n = theta_BN.shape
        p, k, w = ix.num_periods, self.k, self.w
        head_BNH = self._head_RH(theta_BN.reshape(b * n)).view(b, n, -1)
        ctx = self.split.context(cobs_BNC[:, ix.decision_P]).reshape(b * p, -1)
        zom = zom_BPKW * mask_BPK.unsqueeze(-1) if self.masked else zom_BPKW
        g = self.critics.gd_terms(
            ctx,
            head_BNH[:, ix.decision_P].reshape(b * p, -1),
            gd_RKF,
            zx_BPK.reshape(b * p, k),
            zom.reshape(b * p, k, w),
        )
        v = self.critics.state_value(cobs_BNC.reshape(b * n, -1), head_BNH.reshape(b * n, -1)).view(b, n)
        return (v + ix.spread(g.sum(dim=-1).view(b, p))).view(1, b * n)

    def _factorised_target(
        self,
        batch: dict[str, torch.Tensor],
        cobs_BNC: torch.Tensor,
        js: torch.Tensor,
        th1: torch.Tensor,
        zx_BJK: torch.Tensor,
        zo_BJKW: torch.Tensor,
        xi_BJK: torch.Tensor,
        gd_dec: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """(B·J,) the target critic's Q at the bootstrap slots js with the target joint action:
        the per-GD terms at the decision slot of js's period, with the heading there — the
        target UAV actor's where js is that decision slot, else the stored one.

        The per-GD terms are evaluated only at the bootstrap slots where they count (active:
        at/after their period's decision; elsewhere they are multiplied by 0 — with period
        targets and N_local ≥ 1 that is every bootstrap slot, a period's first slot, so g is
        not evaluated at all), and the GDs' features at the decision slots are `gd_dec`'s (the
        update's own, (B·P, K, F)) when given: the same values as recomputing them."""
        critic = self.target_critics
        assert isinstance(critic, FactorisedCritic) and self.gd_geometry is not None
        ix = self.index
        b, nj = zx_BJK.shape[:2]
        k, w = self.k, self.w
        head_j = self._head_RH(th1).view(b, nj, -1)
        v = critic.state_value(cobs_BNC[:, js].reshape(b * nj, -1), head_j.reshape(b * nj, -1))
        live = (ix.active_N[js] > 0).nonzero().squeeze(1)  # columns of js whose g counts
        if len(live) == 0:
            return v
        ja = js[live]
        m = b * len(ja)
        per = ix.period_N[ja]
        dslot = ix.decision_P[per]
        head_stored = self._head_RH(batch["theta"][:, dslot].reshape(m)).view(b, len(ja), -1)
        head_dec = torch.where(ix.is_decision_N[ja].view(1, -1, 1), head_j[:, live], head_stored)
        if gd_dec is not None:
            gd = gd_dec.view(b, ix.num_periods, k, -1)[:, per].reshape(m, k, -1)
        else:
            gd = self.gd_geometry.features(batch["obs"][:, dslot].reshape(m, -1))
        zo, xi = zo_BJKW[:, live], xi_BJK[:, live]
        zom = zo * xi.unsqueeze(-1) if self.masked else zo
        ctx = self.split.context(cobs_BNC[:, dslot]).reshape(m, -1)
        g = critic.gd_terms(ctx, head_dec.reshape(m, -1), gd, zx_BJK[:, live].reshape(m, k), zom.reshape(m, k, w))
        g_sum = torch.zeros(b, nj)
        g_sum[:, live] = g.sum(dim=-1).view(b, len(ja)) * ix.active_N[ja]
        return v + g_sum.view(-1)

    def _gating_step_factorised(
        self,
        cobs_BNC: torch.Tensor,
        theta_BN: torch.Tensor,
        zx_BPK: torch.Tensor,
        zo_logits: torch.Tensor,
        gd_RKF: torch.Tensor,
        expl: Exploration,
    ) -> torch.Tensor:
        """The critic-guided gating loss with the factorised critic: at *every* decision state of
        the mini-batch, the exact best U-subset is the top-U of the per-GD marginal values."""
        assert isinstance(self.critics, FactorisedCritic)
        ix = self.index
        b = cobs_BNC.shape[0]
        k, w, p = self.k, self.w, ix.num_periods
        rows = ix.has_decision_P.repeat(b).nonzero().squeeze(1)
        ctx = self.split.context(cobs_BNC[:, ix.decision_P]).reshape(b * p, -1)[rows]
        head = self._head_RH(theta_BN[:, ix.decision_P].reshape(b * p))[rows]
        om = torch.softmax(zo_logits.detach().reshape(b * p, k, w)[rows] / expl.tau_omega, dim=-1)
        zx_d = zx_BPK.reshape(b * p, k)[rows]
        with torch.no_grad():
            best = hard_top_k(self.critics.marginal_values(ctx, head, gd_RKF[rows], om, masked=self.masked), self.u)
        return -(best * torch.log_softmax(zx_d, dim=-1)).sum(dim=-1).mean()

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
        assert isinstance(self.critics, FactorisedCritic) and self.gd_geometry is not None
        d = obs_DO.shape[0]
        cand = cand_CK.unsqueeze(1).expand(-1, d, -1)
        return self.critics.score_subsets(
            cobs_DC,
            self.split.context(cobs_DC),
            self._head_RH(theta_D),
            self.gd_geometry.features(obs_DO),
            zom_DKW,
            cand,
            masked=self.masked,
        )

    def _swap_candidates(self, zx_DK: torch.Tensor) -> torch.Tensor:
        """(C, D, K) the current top-U and C − 1 random one-swap neighbours of it (K large)."""
        d, k = zx_DK.shape
        c = self.cfg.gating_candidates
        base = hard_top_k(zx_DK, self.u)
        r = torch.rand((2, c - 1, d, k), generator=self.noise_gen)
        drop = torch.nn.functional.one_hot((r[0] * base).argmax(dim=-1), k).float()
        add = torch.nn.functional.one_hot((r[1] * (1 - base)).argmax(dim=-1), k).float()
        return torch.cat([base.unsqueeze(0), base - drop + add])

    # -- one update --------------------------------------------------------------------------------
    def update(
        self, batch: dict[str, torch.Tensor], lam: float, expl: Exploration, progress: float = 1.0
    ) -> UpdateStats:
        """One gradient step; `progress` = e / episodes now (the actors' fingerprint)."""
        cfg, ix = self.cfg, self.index
        obs, uav_obs, theta = batch["obs"], batch["uav_obs"], batch["theta"]
        cobs = self.critic_inputs(batch)
        cobs_now = self.critic_inputs(batch, progress) if cfg.critic_fingerprint else cobs
        b, n, _ = obs.shape
        k, w, p = self.k, self.w, ix.num_periods
        bn = b * n
        r = self.rewards(batch, lam)
        xi_N = ix.spread(batch["xi"])
        cobs_flat = cobs.reshape(bn, -1)
        dec_obs = obs[:, ix.decision_P].reshape(b * p, -1)
        gd_dec = self.decision_gd_features(obs) if self.factorised else None

        with torch.no_grad():
            y = self._targets(batch, r, cobs, expl, gd_dec)

        if gd_dec is not None:
            q = self._factorised_q(cobs, theta, batch["zxi"], batch["zom"], batch["xi"], gd_dec)
        else:
            a = assemble_action(
                self.head_features(theta.reshape(bn)),
                ix.spread(batch["zxi"]).reshape(bn, k),
                ix.spread(batch["zom"]).reshape(bn, k, w),
                xi_N.reshape(bn, k),
                masked=self.masked,
            )
            q = self.critics(cobs_flat, a)
        critic_loss = ((q - y) ** 2).mean(dim=1).sum()
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        if cfg.grad_clip > 0:
            nn.utils.clip_grad_norm_(self.critics.parameters(), cfg.grad_clip)
        self.critic_opt.step()

        actor_loss = torch.zeros(())
        gating_loss = torch.zeros(())
        if self.actor_opt is not None:
            self.critics.requires_grad_(False)
            try:
                residual_loss = torch.zeros(())
                if self.uav is not None:
                    th, delta = self.uav.heading_and_residual(uav_obs.reshape(bn, -1))
                    if self.uav.residual and cfg.heading_residual_penalty > 0:
                        residual_loss = cfg.heading_residual_penalty * (delta**2).mean()
                else:
                    th = theta.reshape(bn)
                mask_N = xi_N
                mask_P = batch["xi"]
                if self.inference is not None:
                    zx_logits, zo_logits = self.inference(dec_obs)
                    gx = self._gumbel(tuple(zx_logits.shape))
                    go = self._gumbel(tuple(zo_logits.shape))
                    zx, zo, mask = self.live_decision(zx_logits, zo_logits, gx, go, batch, expl)
                    zx, zo = zx.view(b, p, k), zo.view(b, p, k, w)
                    mask_P = mask.view(b, p, k)
                    mask_N = ix.spread(mask_P)
                    if cfg.gating_step > 0 and cfg.team.learns_router and gd_dec is not None:
                        gating_loss = self._gating_step_factorised(
                            cobs_now, theta, zx_logits.view(b, p, k), zo_logits, gd_dec, expl
                        )
                    elif cfg.gating_step > 0 and cfg.team.learns_router:
                        gating_loss = self._gating_step(cobs_now, theta, zx_logits.view(b, p, k), zo_logits, expl)
                else:
                    zx, zo = batch["zxi"], batch["zom"]
                if gd_dec is not None:
                    q_live = self._factorised_q(cobs_now, th.view(b, n), zx, zo, mask_P, gd_dec)
                    actor_loss = -q_live.mean(dim=1).sum()
                else:
                    a_live = assemble_action(
                        self.head_features(th),
                        ix.spread(zx).reshape(bn, k),
                        ix.spread(zo).reshape(bn, k, w),
                        mask_N.reshape(bn, k),
                        masked=self.masked,
                    )
                    actor_loss = -self.critics(cobs_now.reshape(bn, -1), a_live).mean(dim=1).sum()
                total = actor_loss + cfg.gating_step * gating_loss if cfg.gating_step > 0 else actor_loss
                if cfg.heading_residual_penalty > 0:
                    total = total + residual_loss
                self.actor_opt.zero_grad(set_to_none=True)
                total.backward()
                if cfg.grad_clip > 0:
                    nn.utils.clip_grad_norm_(self.actor_params, cfg.grad_clip)
                self.actor_opt.step()
            finally:
                self.critics.requires_grad_(True)

        soft_update(self.target_critics, self.critics, cfg.tau_critic)
        for tgt, src in ((self.target_uav, self.uav), (self.target_inference, self.inference)):
            if tgt is not None and src is not None:
                soft_update(tgt, src, cfg.tau_actor)
        self.updates += 1
        with torch.no_grad():
            ret0 = r.sum(dim=1).mean()
            q0 = q.view(-1, b, n)[:, :, 0].sum(dim=0).mean()
        return UpdateStats(
            critic_loss=float(critic_loss.detach()),
            actor_loss=float(actor_loss.detach()),
            q_mean=float(q.detach().mean()),
            target_mean=float(y.mean()),
            td_error=float((q.detach() - y).abs().mean()),
            gating_loss=float(gating_loss.detach()),
            q0_mean=float(q0),
            return0_mean=float(ret0),
        )

    def _heuristic_parts(
        self, batch: dict[str, torch.Tensor], zx: torch.Tensor, zo: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A heuristic router's (experts') stored one-hots in place of the network's ẑ_ξ (ẑ_ω):
        the critic sees what acted, and the unused half of the network gets no gradient."""
        team = self.cfg.team
        return (zx if team.learns_router else batch["zxi"], zo if team.learns_experts else batch["zom"])

    # -- parameters, checkpoints -------------------------------------------------------------------
    def modules(self) -> dict[str, nn.Module]:
        named: dict[str, nn.Module | None] = {
            "uav": self.uav,
            "inference": self.inference,
            "critics": self.critics,
            "target_uav": self.target_uav,
            "target_inference": self.target_inference,
            "target_critics": self.target_critics,
        }
        return {k: v for k, v in named.items() if v is not None}

    def state_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {name: m.state_dict() for name, m in self.modules().items()}
        out["critic_opt"] = self.critic_opt.state_dict()
        if self.actor_opt is not None:
            out["actor_opt"] = self.actor_opt.state_dict()
        out["noise_gen"] = self.noise_gen.get_state()
        out["updates"] = self.updates
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name, m in self.modules().items():
            m.load_state_dict(state[name])
        self.critic_opt.load_state_dict(state["critic_opt"])
        if self.actor_opt is not None:
            self.actor_opt.load_state_dict(state["actor_opt"])
        self.noise_gen.set_state(state["noise_gen"])
        self.updates = int(state["updates"])

    def parameter_hash(self) -> str:
        """SHA-256 over every parameter and buffer of every network (targets included)."""
        import hashlib

        h = hashlib.sha256()
        for name, m in sorted(self.modules().items()):
            for key, t in sorted(m.state_dict().items()):
                h.update(f"{name}.{key}".encode())
                h.update(t.detach().contiguous().numpy().tobytes())
        return h.hexdigest()
