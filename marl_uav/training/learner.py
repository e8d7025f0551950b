"""The HDRL-MoE learner (paper §IV-D, Algorithm 1): networks, targets, optimisers, one update.

`update(batch, ...) -> UpdateStats` on a mini-batch of whole episodes (B episodes × N slots):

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
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from agents.networks import (
    Critics,
    InferenceActor,
    MoEInference,
    MonolithicInference,
    UAVActor,
    assemble_action,
    gumbel_softmax,
    soft_update,
)
from marl_uav.sim.rng import stream
from marl_uav.sim.schedule import Schedule
from marl_uav.training.collector import Exploration
from marl_uav.training.config import TrainConfig


@dataclass(frozen=True)
class UpdateStats:
    critic_loss: float
    actor_loss: float
    q_mean: float
    target_mean: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def torch_seed(seed: int, name: str) -> int:
    return int(stream(seed, name).integers(0, 2**63 - 1))


class SlotIndex:
    """Static index arrays from the schedule: slot → period, slot active (at/after its period's
    decision), period → decision slot (0 for a period without one; it is never active)."""

    def __init__(self, schedule: Schedule) -> None:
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
        self.num_slots, self.num_periods = n, p

    def spread(self, x_BP: torch.Tensor) -> torch.Tensor:
        """(B, P, ...) per-period values → (B, N, ...) per slot, zero before each decision."""
        out = x_BP[:, self.period_N]
        return out * self.active_N.view(1, -1, *([1] * (out.dim() - 2)))


class Learner:
    """Networks, targets and optimisers of one method; `update` is one gradient step."""

    def __init__(
        self, cfg: TrainConfig, *, schedule: Schedule, obs_dim: int, critic_obs_dim: int, num_gds: int, num_ratios: int
    ) -> None:
        self.cfg = cfg
        self.index = SlotIndex(schedule)
        self.k, self.w = num_gds, num_ratios
        uav_dim = obs_dim + 2 * num_gds
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(torch_seed(cfg.seed, "init"))
            self.uav: UAVActor | None = UAVActor(uav_dim, cfg.actor_hidden) if cfg.learns_heading else None
            self.inference: InferenceActor | None = None
            if cfg.learns_inference and cfg.monolithic:
                self.inference = MonolithicInference(obs_dim, cfg.actor_hidden, num_gds, num_ratios)
            elif cfg.learns_inference:
                self.inference = MoEInference(obs_dim, cfg.actor_hidden, num_gds, num_ratios, cfg.expert_hidden)
            self.critics = Critics(
                critic_obs_dim, cfg.critic_hidden, num_gds, num_ratios, decentralised=cfg.decentralised_critics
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
        self.updates = 0

    # -- one update --------------------------------------------------------------------------------
    def _gumbel(self, shape: tuple[int, ...]) -> torch.Tensor:
        u = torch.rand(shape, generator=self.noise_gen).clamp_(1e-10, 1.0 - 1e-7)
        return -torch.log(-torch.log(u))

    def update(self, batch: dict[str, torch.Tensor], lam: float, expl: Exploration) -> UpdateStats:
        cfg, ix = self.cfg, self.index
        obs, uav_obs, theta = batch["obs"], batch["uav_obs"], batch["theta"]
        cobs = batch["critic_obs"] if "critic_obs" in batch else obs
        b, n, _ = obs.shape
        k, w, p = self.k, self.w, ix.num_periods
        bn = b * n
        r = batch["r_inf"] - lam * batch["dev_km2"]
        xi_N = ix.spread(batch["xi"])
        a = assemble_action(
            theta.reshape(bn),
            ix.spread(batch["zxi"]).reshape(bn, k),
            ix.spread(batch["zom"]).reshape(bn, k, w),
            xi_N.reshape(bn, k),
            masked=self.masked,
        )
        cobs_flat = cobs.reshape(bn, -1)
        dec_obs = obs[:, ix.decision_P].reshape(b * p, -1)

        with torch.no_grad():
            m = b * (n - 1)
            if self.target_uav is not None:
                th1 = self.target_uav(uav_obs[:, 1:].reshape(m, -1))
            else:
                th1 = theta[:, 1:].reshape(m)
            if self.target_inference is not None:
                zx, zo = self.target_inference(dec_obs)
                zx = torch.softmax(zx / expl.tau_xi, dim=-1).view(b, p, k)
                zo = torch.softmax(zo / expl.tau_omega, dim=-1).view(b, p, k, w)
                zx, zo = self._heuristic_parts(batch, zx, zo)
            else:
                zx, zo = batch["zxi"], batch["zom"]
            a1 = assemble_action(
                th1,
                ix.spread(zx)[:, 1:].reshape(m, k),
                ix.spread(zo)[:, 1:].reshape(m, k, w),
                xi_N[:, 1:].reshape(m, k),
                masked=self.masked,
            )
            q1 = self.target_critics(cobs[:, 1:].reshape(m, -1), a1).view(-1, b, n - 1)
            y = r.unsqueeze(0).repeat(q1.shape[0], 1, 1)
            y[:, :, :-1] += cfg.gamma * q1
            y = y.view(-1, bn)

        q = self.critics(cobs_flat, a)
        critic_loss = ((q - y) ** 2).mean(dim=1).sum()
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        if cfg.grad_clip > 0:
            nn.utils.clip_grad_norm_(self.critics.parameters(), cfg.grad_clip)
        self.critic_opt.step()

        actor_loss = torch.zeros(())
        if self.actor_opt is not None:
            self.critics.requires_grad_(False)
            try:
                th = self.uav(uav_obs.reshape(bn, -1)) if self.uav is not None else theta.reshape(bn)
                mask_N = xi_N
                if self.inference is not None:
                    zx, zo = self.inference(dec_obs)
                    zx = gumbel_softmax(zx, expl.tau_xi, self._gumbel(tuple(zx.shape))).view(b, p, k)
                    zo = gumbel_softmax(zo, expl.tau_omega, self._gumbel(tuple(zo.shape))).view(b, p, k, w)
                    if self.masked and cfg.gating_gradient == "straight_through":
                        # Forward value = the stored hard ξ (experts stay masked); backward also
                        # reaches the gating through the mask: ∂Q/∂ξ_k = Σ_j ∂Q/∂(ξẑ_ω)_kj · ẑ_ω,kj.
                        mask_N = ix.spread(batch["xi"] + zx - zx.detach())
                    zx, zo = self._heuristic_parts(batch, zx, zo)
                else:
                    zx, zo = batch["zxi"], batch["zom"]
                a_live = assemble_action(
                    th,
                    ix.spread(zx).reshape(bn, k),
                    ix.spread(zo).reshape(bn, k, w),
                    mask_N.reshape(bn, k),
                    masked=self.masked,
                )
                actor_loss = -self.critics(cobs_flat, a_live).mean(dim=1).sum()
                self.actor_opt.zero_grad(set_to_none=True)
                actor_loss.backward()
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
        return UpdateStats(
            critic_loss=float(critic_loss.detach()),
            actor_loss=float(actor_loss.detach()),
            q_mean=float(q.detach().mean()),
            target_mean=float(y.mean()),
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
