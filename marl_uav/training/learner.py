"""The HDRL-MoE learner (paper §IV-D, Algorithm 1): critics, targets, optimisers, one update.

`Learner(cfg, shape, policy, critics)` trains the acting networks of an `agents.policy.Policy` in
place and owns everything else an update needs: the critic(s), the target networks, the two Adam
optimisers and the actor-noise generator. `update(batch: ReplayBatch, λ, exploration, progress)
-> UpdateStats` is one gradient step on B whole episodes (N slots, P periods), and reads as the
algorithm does:

    target (no gradient) → critic step → actor step (with the gating step) → soft update

Each step is a method here; what differs between the paper's update and ours is which step
functions an `UpdatePath` composes (`PATHS`, `train.update_path`), not switches inside them:

* **paper** (Algorithm 1 as stated). Stored joint action ã[n] = [θ[n], ẑ_ξ, ξ ⊙ ẑ_ω] with the
  period's decision vectors held from its decision slot to its end and zeros before it. Critic:
  y[n] = r[n] + γ·Q'(o[n+1], â[n+1]) with â from the target actors — θ' from the target UAV
  actor at n+1, the inference part softmax(z'/τ) of the target inference actor at the decision
  observation of n+1's period, masked by the stored ξ of that period; at the last slot y = r;
  loss = MSE. Actors: maximise Q(o[n], ã_live[n]) with θ from the live UAV actor and the
  inference part from a fresh Gumbel-softmax sample masked by the *stored* hard ξ (masked
  gradient propagation). Soft target updates with τ_a, τ_c.
* **ours** (the default; docs/training.md, "The update path"): the same losses with every joint
  action one that can occur (`consistent_target_decision`, `own_top_u_mask`), the relaxed top-U
  (`relax.relaxed_top_k`), the phase, reference offsets and replay fingerprint in the critic
  input (`extended_critic_input`), period-aligned targets (`slots.SlotIndex`), the local-answer
  baseline and the deviation charged to the heading that causes it (`our_rewards`), θ as
  (cos θ, sin θ), the residual UAV actor with its penalty, and the critic-guided gating step.

Rewards are recomputed here as r = r_inf − λ·dev_km² with the λ passed in (fixed or Lagrangian).
The critic architecture (`train.critic_arch`: flat, the paper's, or factorised, ours) is how Q,
Q' and the gating step's best subset are computed (`marl_uav.training.qvalues`). Teams
(`train.team`): a monolithic inference network has no mask; a heuristic heading means no UAV
actor (θ is the stored heading, also at n+1); a heuristic router (experts) puts the stored
one-hots of its hard decisions in place of ẑ_ξ (ẑ_ω), so the critic sees what acted and the other
half of the MoE learns alone (masked by the stored ξ as always); with both heuristic there is no
inference actor; `critics: decentralised` has one critic per group.
"""

from __future__ import annotations

import copy
import hashlib
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, Literal

import torch
from torch import nn

from agents.networks import ReferenceFrame
from agents.policy import Policy, Relaxation
from marl_uav.sim.rng import stream
from marl_uav.sim.schedule import Schedule
from marl_uav.training.collector import Exploration
from marl_uav.training.config import PATH_DEFAULTS, TrainConfig
from marl_uav.training.critics import HEADING_DIMS, Critics, heading_features, soft_update
from marl_uav.training.factorised_critic import CriticSplit, FactorisedCritic, GDGeometry
from marl_uav.training.qvalues import FactorisedQ, FlatQ
from marl_uav.training.relax import gumbel_softmax, hard_top_k, relaxed_top_k
from marl_uav.training.replay import ReplayBatch
from marl_uav.training.slots import SlotIndex


@dataclass(frozen=True, kw_only=True)
class UpdateStats:
    """What one update reports (the log's update columns)."""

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


@dataclass(frozen=True, eq=False)
class RunShape:
    """What a run's networks are sized and wired from (the world's shapes, `build.run_shape`)."""

    schedule: Schedule
    obs_dim: int
    critic_obs_dim: int
    num_gds: int
    num_ratios: int
    max_offload: int
    frame: ReferenceFrame
    gd_geometry: GDGeometry | None
    ratio_fractions: tuple[float, ...]


@dataclass(frozen=True, eq=False)
class UpdateInputs:
    """One mini-batch as the update's steps read it."""

    batch: ReplayBatch
    r_BN: torch.Tensor
    """The reward the critic learns (`UpdatePath.rewards`)."""
    cobs_BNC: torch.Tensor
    """What the critic sees beside ã, with each episode's stored fingerprint."""
    cobs_now_BNC: torch.Tensor
    """The same at the current fingerprint (the actors are scored at it)."""
    gd_RKF: torch.Tensor | None
    """(B·P, K, F) the GDs' own features at each period's decision slot (factorised critic)."""

    def head(self, count: int, periods: int) -> UpdateInputs:
        """The same for the first `count` episodes (`train.actor_gd_rows`)."""
        return UpdateInputs(
            batch=self.batch.head(count),
            r_BN=self.r_BN[:count],
            cobs_BNC=self.cobs_BNC[:count],
            cobs_now_BNC=self.cobs_now_BNC[:count],
            gd_RKF=None if self.gd_RKF is None else self.gd_RKF[: count * periods],
        )


# -- the steps that differ between the two paths ------------------------------------------------------
def paper_rewards(batch: ReplayBatch, lam: float) -> torch.Tensor:
    """(B, N) r = r_inf − λ·dev, each term at its own slot."""
    return batch.r_inf_BN - lam * batch.dev_km2_BN


def our_rewards(batch: ReplayBatch, lam: float) -> torch.Tensor:
    """(B, N) r = (r_inf − r_local) − λ·dev with slot n holding slot n+1's deviation (slot 0 also
    its own): the local answers' CE, which no decision affects, is the baseline; the deviation
    is the consequence of θ[n]. With γ = 1 every return's optimum is unchanged."""
    r_inf = batch.r_inf_BN - batch.r_local_BN
    dev = torch.cat([batch.dev_km2_BN[:, 1:], torch.zeros_like(batch.dev_km2_BN[:, :1])], dim=1)
    dev[:, 0] += batch.dev_km2_BN[:, 0]
    return r_inf - lam * dev


def observation_critic_input(learner: Learner, batch: ReplayBatch, progress: float | None) -> torch.Tensor:
    """(B, N, C) o[n] (or the state, `train.critic_input`): what the paper's critic sees."""
    return batch.critic_obs_BNC if batch.critic_obs_BNC is not None else batch.obs_BND


def extended_critic_input(learner: Learner, batch: ReplayBatch, progress: float | None) -> torch.Tensor:
    """(B, N, C + S + 4 + 1) o[n] (or the state), the slot's phase one-hot over N_sync, the
    offsets to the reference checkpoints n and n+1, and the fingerprint — the stored one, or
    `progress` (the current one, for scoring the actors)."""
    cobs = observation_critic_input(learner, batch, progress)
    b, n = cobs.shape[:2]
    phase = learner.index.phase_NS.unsqueeze(0).expand(b, -1, -1)
    o = batch.obs_BND.reshape(b * n, -1).numpy()
    reference = torch.from_numpy(learner.frame.features_np(o, (0, 1))).view(b, n, 4)
    if progress is None:
        assert batch.fingerprint_B1 is not None, "our update path's critic needs the episodes' fingerprints"
        fp = batch.fingerprint_B1
    else:
        fp = torch.full((b, 1), float(progress))
    return torch.cat([cobs, phase, reference, fp.view(b, 1, 1).expand(b, n, 1)], dim=-1)


Decision = tuple[torch.Tensor, torch.Tensor, torch.Tensor]
"""(ẑ_ξ (B, J, K), ẑ_ω (B, J, K, W), expert mask (B, J, K)) at J slots."""


def paper_target_decision(learner: Learner, batch: ReplayBatch, js: torch.Tensor, expl: Exploration) -> Decision:
    """The target actor's relaxed ẑ of each bootstrap slot's period with the *stored* ξ as mask
    (the paper's pairing)."""
    ix = learner.index
    held = learner.held_decision(batch, js)
    if learner.target_inference is None:  # heuristic inference: its executed decision
        return held
    t_xi, t_om, _ = learner.target_inference_decision(batch, expl)
    return ix.spread(t_xi)[:, js], ix.spread(t_om)[:, js], held[2]


def consistent_target_decision(learner: Learner, batch: ReplayBatch, js: torch.Tensor, expl: Exploration) -> Decision:
    """The target actor decides only at a decision slot, with its own hard top-U (or the
    heuristic router's stored choice); the period's later slots hold the executed decision,
    which is no longer a choice there."""
    ix = learner.index
    held = learner.held_decision(batch, js)
    if learner.target_inference is None or not bool(ix.is_decision_N[js].any()):
        return held  # no inference actor, or no bootstrap slot is a decision slot: nothing to decide
    t_xi, t_om, tzx = learner.target_inference_decision(batch, expl)
    b, p, k = batch.xi_BPK.shape
    t_sel = hard_top_k(tzx, learner.u).view(b, p, k) if learner.cfg.team.learns_router else batch.xi_BPK
    d = ix.is_decision_N[js].view(1, -1, 1)
    return (
        torch.where(d, ix.spread(t_xi)[:, js], held[0]),
        torch.where(d.unsqueeze(-1), ix.spread(t_om)[:, js], held[1]),
        torch.where(d, ix.spread(t_sel)[:, js], held[2]),
    )


def stored_mask(learner: Learner, batch: ReplayBatch, zx_logits: torch.Tensor, gx: torch.Tensor) -> torch.Tensor:
    """The actor loss's expert mask: the stored hard ξ (the paper's)."""
    return batch.xi_BPK.reshape(zx_logits.shape)


def own_top_u_mask(learner: Learner, batch: ReplayBatch, zx_logits: torch.Tensor, gx: torch.Tensor) -> torch.Tensor:
    """The actor loss's expert mask: the fresh sample's own hard top-U (a learned MoE router), so
    the critic is asked about a joint action that can occur; else the stored ξ."""
    if learner.masked and learner.cfg.team.learns_router:
        return hard_top_k((zx_logits + gx).detach(), learner.u)
    return stored_mask(learner, batch, zx_logits, gx)


@dataclass(frozen=True, kw_only=True)
class UpdatePath:
    """One composition of the update's steps (`train.update_path`)."""

    name: str
    relaxation: Relaxation
    """How ẑ_ξ relaxes the U-subset, in the collector and in the actor loss."""
    heading_encoding: Literal["angle", "unit"]
    """How the critic sees θ (`critics.heading_features`)."""
    residual_heading: bool
    """θ = wrap(β + π·tanh f(o)) around the duty path's direction (else π·tanh f(o))."""
    bootstrap: Literal["one_step", "period"]
    """Where targets bootstrap (`SlotIndex`)."""
    critic_input: Callable[[Learner, ReplayBatch, float | None], torch.Tensor]
    critic_extra_dim: Callable[[Schedule], int]
    fingerprint: bool
    """The critic reads the replayed episodes' fingerprints (the trainer stamps them)."""
    rewards: Callable[[ReplayBatch, float], torch.Tensor]
    target_decision: Callable[[Learner, ReplayBatch, torch.Tensor, Exploration], Decision]
    actor_mask: Callable[[Learner, ReplayBatch, torch.Tensor, torch.Tensor], torch.Tensor]
    gating_step: float
    """The gating step's weight when `train.gating_step` is None (0: no step)."""
    residual_penalty: float
    """The residual head's penalty when `train.heading_residual_penalty` is None."""


PATHS: dict[str, UpdatePath] = {
    "paper": UpdatePath(
        name="paper",
        relaxation="softmax",
        heading_encoding="angle",
        residual_heading=False,
        bootstrap="one_step",
        critic_input=observation_critic_input,
        critic_extra_dim=lambda schedule: 0,
        fingerprint=False,
        rewards=paper_rewards,
        target_decision=paper_target_decision,
        actor_mask=stored_mask,
        gating_step=PATH_DEFAULTS["paper"][0],
        residual_penalty=0.0,  # no residual head
    ),
    "ours": UpdatePath(
        name="ours",
        relaxation="relaxed_topk",
        heading_encoding="unit",
        residual_heading=True,
        bootstrap="period",
        critic_input=extended_critic_input,
        critic_extra_dim=lambda schedule: schedule.n_sync + 4 + 1,
        fingerprint=True,
        rewards=our_rewards,
        target_decision=consistent_target_decision,
        actor_mask=own_top_u_mask,
        gating_step=PATH_DEFAULTS["ours"][0],
        residual_penalty=PATH_DEFAULTS["ours"][1] or 0.0,
    ),
}
"""The two update paths: the paper's, and ours (the default)."""


class Learner:
    """Critics, targets and optimisers of one method; `update` is one gradient step on the
    networks of `policy` (trained in place)."""

    def __init__(self, cfg: TrainConfig, shape: RunShape, policy: Policy, critics: Critics | FactorisedCritic) -> None:
        self.cfg, self.policy, self.critics = cfg, policy, critics
        self.path = PATHS[cfg.update_path]
        self.gating_weight = cfg.gating_step if cfg.gating_step is not None else self.path.gating_step
        self.residual_penalty = (
            cfg.heading_residual_penalty if cfg.heading_residual_penalty is not None else self.path.residual_penalty
        )
        self.index = SlotIndex(shape.schedule, gamma=cfg.gamma, target=self.path.bootstrap)
        self.k, self.w, self.u = shape.num_gds, shape.num_ratios, shape.max_offload
        self.frame, self.gd_geometry = shape.frame, shape.gd_geometry
        self.split = CriticSplit(shape.obs_dim)
        self.masked = not cfg.monolithic
        self.qv: FlatQ | FactorisedQ = FactorisedQ(self) if isinstance(critics, FactorisedCritic) else FlatQ(self)
        self.target_uav = copy.deepcopy(policy.uav)
        self.target_inference = copy.deepcopy(policy.inference)
        self.target_critics = copy.deepcopy(critics)
        for t in (self.target_uav, self.target_inference, self.target_critics):
            if t is not None:
                t.requires_grad_(False)
        self.actor_params = policy.parameters()
        self.actor_opt = torch.optim.Adam(self.actor_params, lr=cfg.lr_actor) if self.actor_params else None
        self.critic_opt = torch.optim.Adam(critics.parameters(), lr=cfg.lr_critic)
        self.noise_gen = torch.Generator().manual_seed(torch_seed(cfg.seed, "actor_noise"))
        self.updates = 0

    @property
    def factorised(self) -> bool:
        return isinstance(self.qv, FactorisedQ)

    # -- one update --------------------------------------------------------------------------------
    def update(self, batch: ReplayBatch, lam: float, expl: Exploration, progress: float = 1.0) -> UpdateStats:
        """One gradient step; `progress` = e / 5000 now (the actors' fingerprint)."""
        s = self.inputs(batch, lam, progress)
        with torch.no_grad():
            y_GR = self.targets(s, expl)
        q_GR, critic_loss = self.critic_step(s, y_GR)
        actor_loss, gating_loss = torch.zeros(()), torch.zeros(())
        if self.actor_opt is not None:
            actor_loss, gating_loss = self.actor_step(*self.actor_inputs(s), expl)
        self.soft_update()
        self.updates += 1
        return self.stats(s, q_GR, y_GR, critic_loss, actor_loss, gating_loss)

    def inputs(self, batch: ReplayBatch, lam: float, progress: float) -> UpdateInputs:
        """The rewards, the critic's inputs (stored and current fingerprint) and the GDs' features."""
        cobs = self.critic_inputs(batch)
        return UpdateInputs(
            batch=batch,
            r_BN=self.path.rewards(batch, lam),
            cobs_BNC=cobs,
            cobs_now_BNC=self.critic_inputs(batch, progress),
            gd_RKF=self.decision_gd_features(batch.obs_BND) if self.factorised else None,
        )

    def actor_inputs(self, s: UpdateInputs) -> tuple[UpdateInputs, float]:
        """(what the actor step works on, its loss scale): the whole mini-batch (scale 1), or its
        first episodes within `train.actor_gd_rows` per-GD rows (at least one), scaled by
        B / their count so that the loss estimates the whole batch's."""
        rows = self.cfg.actor_gd_rows
        b = s.r_BN.shape[0]
        p = self.index.num_periods
        if rows is None or rows >= b * p * self.k:
            return s, 1.0
        count = max(1, rows // (p * self.k))
        return s.head(count, p), b / count

    def targets(self, s: UpdateInputs, expl: Exploration) -> torch.Tensor:
        """(G, B·N) y = R[n] + γ^h·Q'(o[nxt], â[nxt]): R the rewards from n up to nxt = n + 1
        (`one_step`) or the next period's start (`period`); no bootstrap past the mission's end.
        With one_step, G = I makes this, operation for operation, the paper's y = r + γ·Q'."""
        ix, batch = self.index, s.batch
        b, n = batch.theta_BN.shape
        js = torch.from_numpy(ix.boot_slots).long()
        if len(js):
            m = b * len(js)
            if self.target_uav is not None:
                th1 = self.target_uav(batch.uav_obs_BNU[:, js].reshape(m, -1))
            else:
                th1 = batch.theta_BN[:, js].reshape(m)
            zx_j, zo_j, xi_j = self.path.target_decision(self, batch, js, expl)
            q1 = self.qv.target_q(s, js, th1, zx_j, zo_j, xi_j)
            boot = q1[:, :, ix.boot_col_N] * ix.boot_weight_N
        else:
            boot = torch.zeros((self.critics.num_critics, b, n))
        y = (s.r_BN @ ix.reward_sum_NN.T).unsqueeze(0) + boot
        return y.reshape(-1, b * n)

    def critic_step(self, s: UpdateInputs, y_GR: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(Q (G, B·N), loss): one Adam step on Σ_g mean (Q_g − y_g)² at the stored joint action."""
        b = s.batch
        q = self.qv.q(self.critics, s.cobs_BNC, b.theta_BN, b.zxi_BPK, b.zom_BPKW, b.xi_BPK, s)  # type: ignore[arg-type]
        loss = ((q - y_GR) ** 2).mean(dim=1).sum()
        self._step(self.critic_opt, loss, list(self.critics.parameters()))
        return q, loss

    def actor_step(self, s: UpdateInputs, loss_scale: float, expl: Exploration) -> tuple[torch.Tensor, torch.Tensor]:
        """(actor loss, gating loss): one Adam step of every actor on −Q at the live joint action
        (θ from the UAV actor, the inference part from a fresh Gumbel sample), plus the gating
        step and the residual head's penalty; the critics are held fixed. `loss_scale` multiplies
        the −Q term (`actor_inputs`: B / sub-batch size, else 1)."""
        batch = s.batch
        b, n = batch.theta_BN.shape
        self.critics.requires_grad_(False)
        try:
            theta, residual_loss = self.live_heading(batch)
            zx, zo, mask, gating_loss = batch.zxi_BPK, batch.zom_BPKW, batch.xi_BPK, torch.zeros(())
            if self.policy.inference is not None:
                zx, zo, mask, gating_loss = self.live_inference(s, expl)
            q = self.qv.q(self.critics, s.cobs_now_BNC, theta.view(b, n), zx, zo, mask, s)  # type: ignore[arg-type]
            actor_loss = -q.mean(dim=1).sum()
            if loss_scale != 1.0:  # a sub-batch (`train.actor_gd_rows`)
                actor_loss = actor_loss * loss_scale
            total = actor_loss + self.gating_weight * gating_loss if self.gating_weight > 0 else actor_loss
            if self.residual_penalty > 0:
                total = total + residual_loss
            self._step(self.actor_opt, total, self.actor_params)
        finally:
            self.critics.requires_grad_(True)
        return actor_loss, gating_loss

    def soft_update(self) -> None:
        """φ' ← τ φ + (1 − τ) φ' for the critics (τ_c) and the actors (τ_a)."""
        soft_update(self.target_critics, self.critics, self.cfg.tau_critic)
        for tgt, src in ((self.target_uav, self.policy.uav), (self.target_inference, self.policy.inference)):
            if tgt is not None and src is not None:
                soft_update(tgt, src, self.cfg.tau_actor)

    # -- pieces of the steps ---------------------------------------------------------------------------
    def _step(self, opt: torch.optim.Optimizer | None, loss: torch.Tensor, params: list[nn.Parameter]) -> None:
        assert opt is not None
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if self.cfg.grad_clip > 0:
            nn.utils.clip_grad_norm_(params, self.cfg.grad_clip)
        opt.step()

    def stats(
        self,
        s: UpdateInputs,
        q: torch.Tensor,
        y: torch.Tensor,
        critic_loss: torch.Tensor,
        actor_loss: torch.Tensor,
        gating_loss: torch.Tensor,
    ) -> UpdateStats:
        b, n = s.r_BN.shape
        with torch.no_grad():
            ret0 = s.r_BN.sum(dim=1).mean()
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

    def critic_inputs(self, batch: ReplayBatch, progress: float | None = None) -> torch.Tensor:
        """(B, N, C) what the critic sees beside ã (`UpdatePath.critic_input`)."""
        return self.path.critic_input(self, batch, progress)

    def head_features(self, theta: torch.Tensor) -> torch.Tensor:
        """θ as the critic sees it (`UpdatePath.heading_encoding`)."""
        return heading_features(theta, "unit") if self.path.heading_encoding == "unit" else theta

    def decision_gd_features(self, obs_BND: torch.Tensor) -> torch.Tensor:
        """(B·P, K, F) the GDs' own features at each period's decision slot."""
        assert self.gd_geometry is not None
        b = obs_BND.shape[0]
        return self.gd_geometry.features(obs_BND[:, self.index.decision_P].reshape(b * self.index.num_periods, -1))

    def relax_xi(self, scores: torch.Tensor, tau: float) -> torch.Tensor:
        """ẑ_ξ from (perturbed) gating scores: one softmax (paper) or the relaxed top-U (ours)."""
        if self.path.relaxation == "relaxed_topk":
            return relaxed_top_k(scores, self.u, tau)
        return torch.softmax(scores / tau, dim=-1)

    def held_decision(self, batch: ReplayBatch, js: torch.Tensor) -> Decision:
        """The stored (executed) decision held at the slots js, zeros before a period's decision."""
        ix = self.index
        return ix.spread(batch.zxi_BPK)[:, js], ix.spread(batch.zom_BPKW)[:, js], ix.spread(batch.xi_BPK)[:, js]

    def target_inference_decision(
        self, batch: ReplayBatch, expl: Exploration
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The target inference actor at every period's decision observation: relaxed ẑ_ξ
        (B, P, K), ẑ_ω (B, P, K, W) (a heuristic part's stored one-hots in its place) and its
        gating logits (B·P, K)."""
        assert self.target_inference is not None
        ix = self.index
        b, p, k = batch.xi_BPK.shape
        tzx, tzo = self.target_inference(batch.obs_BND[:, ix.decision_P].reshape(b * p, -1))
        t_xi = self.relax_xi(tzx, expl.tau_xi).view(b, p, k)
        t_om = torch.softmax(tzo / expl.tau_omega, dim=-1).view(b, p, k, self.w)
        t_xi, t_om = self.heuristic_parts(batch, t_xi, t_om)
        return t_xi, t_om, tzx

    def live_heading(self, batch: ReplayBatch) -> tuple[torch.Tensor, torch.Tensor]:
        """(θ (B·N,), the residual penalty's loss): the live UAV actor's heading, or the stored one."""
        b, n = batch.theta_BN.shape
        if self.policy.uav is None:
            return batch.theta_BN.reshape(b * n), torch.zeros(())
        th, delta = self.policy.uav.heading_and_residual(batch.uav_obs_BNU.reshape(b * n, -1))
        if self.policy.uav.residual and self.residual_penalty > 0:
            return th, self.residual_penalty * (delta**2).mean()
        return th, torch.zeros(())

    def live_inference(
        self, s: UpdateInputs, expl: Exploration
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """The actor loss's relaxed decision from a fresh Gumbel sample — ẑ_ξ (B, P, K), ẑ_ω
        (B, P, K, W), the expert mask (B, P, K) (`UpdatePath.actor_mask`; with
        `gating_gradient = straight_through` its gradient also reaches the gating; with
        `router_update = gating` neither ẑ_ξ nor the mask carries gradient) — and the gating
        step's loss (0 without one). A heuristic part's stored one-hots replace the
        network's relaxed vector (`heuristic_parts`)."""
        batch = s.batch
        assert self.policy.inference is not None
        b, p, k = batch.xi_BPK.shape
        dec_obs = batch.obs_BND[:, self.index.decision_P].reshape(b * p, -1)
        zx_logits, zo_logits = self.policy.inference(dec_obs)
        gx = self._gumbel(tuple(zx_logits.shape))
        go = self._gumbel(tuple(zo_logits.shape))
        zx = self.relax_xi(zx_logits + gx, expl.tau_xi)
        zo = gumbel_softmax(zo_logits, expl.tau_omega, go)
        zx, zo = self.heuristic_parts(batch, zx.view(b, p, k), zo.view(b, p, k, self.w))
        zx, zo = zx.reshape(-1, k), zo.reshape(-1, k, self.w)
        mask = self.path.actor_mask(self, batch, zx_logits, gx)
        if self.masked and self.cfg.gating_gradient == "straight_through":
            # Forward value = the hard ξ (experts stay masked); backward also reaches the gating
            # through the mask: ∂Q/∂ξ_k = Σ_j ∂Q/∂(ξẑ_ω)_kj · ẑ_ω,kj.
            mask = mask + zx - zx.detach()
        if self.cfg.router_update == "gating":  # the router learns from the gating step alone
            zx, mask = zx.detach(), mask.detach()
        gating_loss = torch.zeros(())
        if self.gating_weight > 0 and self.cfg.team.learns_router:
            gating_loss = self.gating_step(s, zx_logits.view(b, p, k), zo_logits, expl)
        return zx.view(b, p, k), zo.view(b, p, k, self.w), mask.view(b, p, k), gating_loss

    def gating_step(
        self, s: UpdateInputs, zx_logits_BPK: torch.Tensor, zo_logits: torch.Tensor, expl: Exploration
    ) -> torch.Tensor:
        """The critic-guided gating loss: the cross-entropy −Σ_{k∈S*} log softmax(z_ξ)_k toward the
        critic's best U-subset S* at the mini-batch's decision states (`qvalues.*.best_subsets`)."""
        best, zx_d = self.qv.best_subsets(s, zx_logits_BPK, zo_logits, expl)
        return -(best * torch.log_softmax(zx_d, dim=-1)).sum(dim=-1).mean()

    def heuristic_parts(
        self, batch: ReplayBatch, zx: torch.Tensor, zo: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A heuristic router's (experts') stored one-hots in place of the network's ẑ_ξ (ẑ_ω):
        the critic sees what acted, and the unused half of the network gets no gradient."""
        team = self.cfg.team
        return (zx if team.learns_router else batch.zxi_BPK, zo if team.learns_experts else batch.zom_BPKW)

    def _gumbel(self, shape: tuple[int, ...]) -> torch.Tensor:
        u = torch.rand(shape, generator=self.noise_gen).clamp_(1e-10, 1.0 - 1e-7)
        return -torch.log(-torch.log(u))

    # -- parameters, checkpoints -------------------------------------------------------------------
    def modules(self) -> dict[str, nn.Module]:
        named: dict[str, nn.Module | None] = {
            **self.policy.modules(),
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
        h = hashlib.sha256()
        for name, m in sorted(self.modules().items()):
            for key, t in sorted(m.state_dict().items()):
                h.update(f"{name}.{key}".encode())
                h.update(t.detach().contiguous().numpy().tobytes())
        return h.hexdigest()


def critic_input_dim(cfg: TrainConfig, shape: RunShape) -> int:
    """Width of the critic's input beside ã (`UpdatePath.critic_input`)."""
    return shape.critic_obs_dim + PATHS[cfg.update_path].critic_extra_dim(shape.schedule)


def heading_dim(cfg: TrainConfig) -> int:
    """Width of θ in the critic's input (1 for the angle, 2 for (cos θ, sin θ))."""
    return HEADING_DIMS[PATHS[cfg.update_path].heading_encoding]
