"""The update's steps, as plain functions of (context, mini-batch, networks), and the two paths
that compose them (`PATHS`, `train.update.update_path`).

One update reads as the algorithm does (`marl_uav.hdrl.learner.Learner.update`):

    inputs → targets (no gradient) → critic step → actor step (with the gating step) → soft update

What differs between the paper's update and ours is which function an `UpdatePath` holds for
each step, not a switch inside one:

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

Rewards are recomputed as r = r_inf − λ·dev_km² with the λ passed in (fixed or Lagrangian).
Teams (`train.team`): a monolithic inference network has no mask; a heuristic heading means no
UAV actor (θ is the stored heading, also at n+1); a heuristic router (experts) puts the stored
one-hots of its hard decisions in place of ẑ_ξ (ẑ_ω), so the critic sees what acted and the
other half of the MoE learns alone (masked by the stored ξ as always); with both heuristic
there is no inference actor; `critics: decentralised` has one critic per group.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from agents.learned import Exploration
from marl_uav.hdrl.config import TrainConfig
from marl_uav.hdrl.context import Decision, UpdateContext, UpdateInputs, UpdatePath
from marl_uav.hdrl.critics import soft_update
from marl_uav.hdrl.qvalues import Networks
from marl_uav.hdrl.relax import gumbel_softmax, hard_top_k
from marl_uav.hdrl.replay import ReplayBatch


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


def observation_critic_input(ctx: UpdateContext, batch: ReplayBatch, progress: float | None) -> torch.Tensor:
    """(B, N, C) o[n] (or the state, `train.nets.critic_input`): what the paper's critic sees."""
    return batch.critic_obs_BNC if batch.critic_obs_BNC is not None else batch.obs_BND


def extended_critic_input(ctx: UpdateContext, batch: ReplayBatch, progress: float | None) -> torch.Tensor:
    """(B, N, C + S + 4 + 1) o[n] (or the state), the slot's phase one-hot over N_sync, the
    offsets to the reference checkpoints n and n+1, and the fingerprint — the stored one, or
    `progress` (the current one, for scoring the actors)."""
    cobs = observation_critic_input(ctx, batch, progress)
    b, n = cobs.shape[:2]
    phase = ctx.index.phase_NS.unsqueeze(0).expand(b, -1, -1)
    o = batch.obs_BND.reshape(b * n, -1).numpy()
    reference = torch.from_numpy(ctx.frame.features_np(o, (0, 1))).view(b, n, 4)
    if progress is None:
        assert batch.fingerprint_B1 is not None, "our update path's critic needs the episodes' fingerprints"
        fp = batch.fingerprint_B1
    else:
        fp = torch.full((b, 1), float(progress))
    return torch.cat([cobs, phase, reference, fp.view(b, 1, 1).expand(b, n, 1)], dim=-1)


def held_decision(ctx: UpdateContext, batch: ReplayBatch, js: torch.Tensor) -> Decision:
    """The stored (executed) decision held at the slots js, zeros before a period's decision."""
    ix = ctx.index
    return ix.spread(batch.zxi_BPK)[:, js], ix.spread(batch.zom_BPKW)[:, js], ix.spread(batch.xi_BPK)[:, js]


def heuristic_parts(
    ctx: UpdateContext, batch: ReplayBatch, zx: torch.Tensor, zo: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """A heuristic router's (experts') stored one-hots in place of the network's ẑ_ξ (ẑ_ω): the
    critic sees what acted, and the unused half of the network gets no gradient."""
    return (zx if ctx.learns_router else batch.zxi_BPK, zo if ctx.learns_experts else batch.zom_BPKW)


def target_inference_decision(
    ctx: UpdateContext, batch: ReplayBatch, target_inference: nn.Module, expl: Exploration
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The target inference actor at every period's decision observation: relaxed ẑ_ξ (B, P, K),
    ẑ_ω (B, P, K, W) (a heuristic part's stored one-hots in its place) and its gating logits
    (B·P, K)."""
    ix = ctx.index
    b, p, k = batch.xi_BPK.shape
    tzx, tzo = target_inference(batch.obs_BND[:, ix.decision_P].reshape(b * p, -1))
    t_xi = ctx.relax_xi(tzx, expl.tau_xi).view(b, p, k)
    t_om = torch.softmax(tzo / expl.tau_omega, dim=-1).view(b, p, k, ctx.w)
    t_xi, t_om = heuristic_parts(ctx, batch, t_xi, t_om)
    return t_xi, t_om, tzx


def paper_target_decision(
    ctx: UpdateContext, batch: ReplayBatch, target_inference: nn.Module | None, js: torch.Tensor, expl: Exploration
) -> Decision:
    """The target actor's relaxed ẑ of each bootstrap slot's period with the *stored* ξ as mask
    (the paper's pairing)."""
    ix = ctx.index
    held = held_decision(ctx, batch, js)
    if target_inference is None:  # heuristic inference: its executed decision
        return held
    t_xi, t_om, _ = target_inference_decision(ctx, batch, target_inference, expl)
    return ix.spread(t_xi)[:, js], ix.spread(t_om)[:, js], held[2]


def consistent_target_decision(
    ctx: UpdateContext, batch: ReplayBatch, target_inference: nn.Module | None, js: torch.Tensor, expl: Exploration
) -> Decision:
    """The target actor decides only at a decision slot, with its own hard top-U (or the
    heuristic router's stored choice); the period's later slots hold the executed decision,
    which is no longer a choice there."""
    ix = ctx.index
    held = held_decision(ctx, batch, js)
    if target_inference is None or not bool(ix.is_decision_N[js].any()):
        return held  # no inference actor, or no bootstrap slot is a decision slot: nothing to decide
    t_xi, t_om, tzx = target_inference_decision(ctx, batch, target_inference, expl)
    b, p, k = batch.xi_BPK.shape
    t_sel = hard_top_k(tzx, ctx.u).view(b, p, k) if ctx.learns_router else batch.xi_BPK
    d = ix.is_decision_N[js].view(1, -1, 1)
    return (
        torch.where(d, ix.spread(t_xi)[:, js], held[0]),
        torch.where(d.unsqueeze(-1), ix.spread(t_om)[:, js], held[1]),
        torch.where(d, ix.spread(t_sel)[:, js], held[2]),
    )


def stored_mask(ctx: UpdateContext, batch: ReplayBatch, zx_logits: torch.Tensor, gx: torch.Tensor) -> torch.Tensor:
    """The actor loss's expert mask: the stored hard ξ (the paper's)."""
    return batch.xi_BPK.reshape(zx_logits.shape)


def own_top_u_mask(ctx: UpdateContext, batch: ReplayBatch, zx_logits: torch.Tensor, gx: torch.Tensor) -> torch.Tensor:
    """The actor loss's expert mask: the fresh sample's own hard top-U (a learned MoE router), so
    the critic is asked about a joint action that can occur; else the stored ξ."""
    if ctx.masked and ctx.learns_router:
        return hard_top_k((zx_logits + gx).detach(), ctx.u)
    return stored_mask(ctx, batch, zx_logits, gx)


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
    ),
}
"""The two update paths: the paper's, and ours (the default). Each path's own gating-step weight
and residual penalty are `marl_uav.hdrl.config.PATH_DEFAULTS`."""


def path_of(cfg: TrainConfig) -> UpdatePath:
    """The update path `cfg` trains with (`train.update.update_path`)."""
    return PATHS[cfg.update.update_path]


# -- the steps every path shares --------------------------------------------------------------------
def update_inputs(ctx: UpdateContext, batch: ReplayBatch, lam: float, progress: float) -> UpdateInputs:
    """The rewards, the critic's inputs (stored and current fingerprint) and the GDs' features."""
    path = ctx.path
    return UpdateInputs(
        batch=batch,
        r_BN=path.rewards(batch, lam),
        cobs_BNC=path.critic_input(ctx, batch, None),
        cobs_now_BNC=path.critic_input(ctx, batch, progress),
        gd_RKF=ctx.decision_gd_features(batch.obs_BND) if ctx.gd_geometry is not None else None,
    )


def targets(ctx: UpdateContext, s: UpdateInputs, nets: Networks, expl: Exploration) -> torch.Tensor:
    """(G, B·N) y = R[n] + γ^h·Q'(o[nxt], â[nxt]): R the rewards from n up to nxt = n + 1
    (`one_step`) or the next period's start (`period`); no bootstrap past the mission's end.
    With one_step, G = I makes this, operation for operation, the paper's y = r + γ·Q'."""
    ix, batch = ctx.index, s.batch
    b, n = batch.theta_BN.shape
    js = torch.from_numpy(ix.boot_slots).long()
    if len(js):
        m = b * len(js)
        if nets.target_uav is not None:
            th1 = nets.target_uav(batch.uav_obs_BNU[:, js].reshape(m, -1))
        else:
            th1 = batch.theta_BN[:, js].reshape(m)
        zx_j, zo_j, xi_j = ctx.path.target_decision(ctx, batch, nets.target_inference, js, expl)
        q1 = nets.q.target_q(ctx, s, js, th1, zx_j, zo_j, xi_j)
        boot = q1[:, :, ix.boot_col_N] * ix.boot_weight_N
    else:
        boot = torch.zeros((nets.q.num_critics, b, n))
    y = (s.r_BN @ ix.reward_sum_NN.T).unsqueeze(0) + boot
    return y.reshape(-1, b * n)


def optimiser_step(
    ctx: UpdateContext, opt: torch.optim.Optimizer, loss: torch.Tensor, params: list[nn.Parameter]
) -> None:
    """One optimiser step on `loss` (gradients clipped as `train.optim.grad_clip` says)."""
    opt.zero_grad(set_to_none=True)
    loss.backward()
    ctx.clip(params)
    opt.step()


def critic_loss(
    ctx: UpdateContext, s: UpdateInputs, nets: Networks, y_GR: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """(Q (G, B·N), loss): Σ_g mean (Q_g − y_g)² at the stored joint action."""
    b = s.batch
    q = nets.q.q(ctx, s, s.cobs_BNC, b.theta_BN, b.zxi_BPK, b.zom_BPKW, b.xi_BPK)
    return q, ((q - y_GR) ** 2).mean(dim=1).sum()


def live_heading(ctx: UpdateContext, batch: ReplayBatch, nets: Networks) -> tuple[torch.Tensor, torch.Tensor]:
    """(θ (B·N,), the residual penalty's loss): the live UAV actor's heading, or the stored one."""
    b, n = batch.theta_BN.shape
    uav = nets.policy.uav
    if uav is None:
        return batch.theta_BN.reshape(b * n), torch.zeros(())
    th, delta = uav.heading_and_residual(batch.uav_obs_BNU.reshape(b * n, -1))
    if uav.residual and ctx.residual_penalty > 0:
        return th, ctx.residual_penalty * (delta**2).mean()
    return th, torch.zeros(())


def gumbel(nets: Networks, shape: tuple[int, ...]) -> torch.Tensor:
    """Gumbel(0, 1) noise of the actor loss (the actor-noise stream)."""
    u = torch.rand(shape, generator=nets.noise).clamp_(1e-10, 1.0 - 1e-7)
    return -torch.log(-torch.log(u))


def gating_loss(
    ctx: UpdateContext,
    s: UpdateInputs,
    nets: Networks,
    zx_logits_BPK: torch.Tensor,
    zo_logits: torch.Tensor,
    expl: Exploration,
) -> torch.Tensor:
    """The critic-guided gating loss: the cross-entropy −Σ_{k∈S*} log softmax(z_ξ)_k toward the
    critic's best U-subset S* at the mini-batch's decision states (`QFunction.best_subsets`)."""
    best, zx_d = nets.q.best_subsets(ctx, s, zx_logits_BPK, zo_logits, expl, nets.noise)
    return -(best * torch.log_softmax(zx_d, dim=-1)).sum(dim=-1).mean()


def live_inference(
    ctx: UpdateContext, s: UpdateInputs, nets: Networks, inference: nn.Module, expl: Exploration
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The actor loss's relaxed decision from a fresh Gumbel sample — ẑ_ξ (B, P, K), ẑ_ω
    (B, P, K, W), the expert mask (B, P, K) (`UpdatePath.actor_mask`, then the context's
    `mask_gradient` and `router_gradient`) — and the gating step's loss (0 without one). A
    heuristic part's stored one-hots replace the network's relaxed vector (`heuristic_parts`)."""
    batch = s.batch
    b, p, k = batch.xi_BPK.shape
    dec_obs = batch.obs_BND[:, ctx.index.decision_P].reshape(b * p, -1)
    zx_logits, zo_logits = inference(dec_obs)
    gx = gumbel(nets, tuple(zx_logits.shape))
    go = gumbel(nets, tuple(zo_logits.shape))
    zx = ctx.relax_xi(zx_logits + gx, expl.tau_xi)
    zo = gumbel_softmax(zo_logits, expl.tau_omega, go)
    zx, zo = heuristic_parts(ctx, batch, zx.view(b, p, k), zo.view(b, p, k, ctx.w))
    zx, zo = zx.reshape(-1, k), zo.reshape(-1, k, ctx.w)
    mask = ctx.mask_gradient(ctx.path.actor_mask(ctx, batch, zx_logits, gx), zx)
    zx, mask = ctx.router_gradient(zx, mask)
    g_loss = torch.zeros(())
    if ctx.gating_weight > 0 and ctx.learns_router:
        g_loss = gating_loss(ctx, s, nets, zx_logits.view(b, p, k), zo_logits, expl)
    return zx.view(b, p, k), zo.view(b, p, k, ctx.w), mask.view(b, p, k), g_loss


def actor_loss(
    ctx: UpdateContext, s: UpdateInputs, nets: Networks, loss_scale: float, expl: Exploration
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(the loss to step on, the actor loss, the gating loss): −Q at the live joint action (θ
    from the UAV actor, the inference part from a fresh Gumbel sample) times `loss_scale`
    (`UpdateContext.actor_batch`), plus the gating step and the residual head's penalty. Call
    with the critics held fixed (`Learner.actor_step`)."""
    batch = s.batch
    b, n = batch.theta_BN.shape
    theta, residual_loss = live_heading(ctx, batch, nets)
    zx, zo, mask, g_loss = batch.zxi_BPK, batch.zom_BPKW, batch.xi_BPK, torch.zeros(())
    if nets.policy.inference is not None:
        zx, zo, mask, g_loss = live_inference(ctx, s, nets, nets.policy.inference, expl)
    q = nets.q.q(ctx, s, s.cobs_now_BNC, theta.view(b, n), zx, zo, mask)
    a_loss = -q.mean(dim=1).sum()
    if loss_scale != 1.0:  # a sub-batch (`train.update.actor_gd_rows`)
        a_loss = a_loss * loss_scale
    total = a_loss + ctx.gating_weight * g_loss if ctx.gating_weight > 0 else a_loss
    if ctx.residual_penalty > 0:
        total = total + residual_loss
    return total, a_loss, g_loss


def soft_update_targets(nets: Networks, tau_critic: float, tau_actor: float) -> None:
    """φ' ← τ φ + (1 − τ) φ' for the critics (τ_c) and the actors (τ_a)."""
    soft_update(nets.q.target_critics, nets.q.critics, tau_critic)
    for tgt, src in ((nets.target_uav, nets.policy.uav), (nets.target_inference, nets.policy.inference)):
        if tgt is not None and src is not None:
            soft_update(tgt, src, tau_actor)


def update_stats(
    s: UpdateInputs,
    q: torch.Tensor,
    y: torch.Tensor,
    c_loss: torch.Tensor,
    a_loss: torch.Tensor,
    g_loss: torch.Tensor,
) -> UpdateStats:
    """The update's statistics (`UpdateStats`)."""
    b, n = s.r_BN.shape
    with torch.no_grad():
        ret0 = s.r_BN.sum(dim=1).mean()
        q0 = q.view(-1, b, n)[:, :, 0].sum(dim=0).mean()
    return UpdateStats(
        critic_loss=float(c_loss.detach()),
        actor_loss=float(a_loss.detach()),
        q_mean=float(q.detach().mean()),
        target_mean=float(y.mean()),
        td_error=float((q.detach() - y).abs().mean()),
        gating_loss=float(g_loss.detach()),
        q0_mean=float(q0),
        return0_mean=float(ret0),
    )
