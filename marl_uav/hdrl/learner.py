"""The HDRL-MoE learner (paper §IV-D, Algorithm 1): the networks, their targets, the optimisers
and one update.

`Learner(cfg, shape, policy, critics)` trains the acting networks of an `agents.policy.Policy` in
place and owns everything else an update needs: the Q-function (the critic(s) and their targets,
`marl_uav.hdrl.qvalues`), the target actors, the two Adam optimisers and the actor-noise
generator. `update(batch, λ, exploration, progress) -> UpdateStats` is one gradient step on B
whole episodes (N slots, P periods) and reads as the algorithm does:

    inputs → target (no gradient) → critic step → actor step (with the gating step) → soft update

Each step is a function of the run's `UpdateContext`, the mini-batch and the `Networks`
(`marl_uav.hdrl.paths`); the update path (`train.update.update_path`: the paper's or ours) and
every other switch of the config chose those functions once, when the context was built.
"""

from __future__ import annotations

import hashlib
from typing import Any

import torch
from torch import nn

from agents.learned import Exploration
from agents.policy import Policy
from marl_uav.hdrl import paths
from marl_uav.hdrl.config import TrainConfig
from marl_uav.hdrl.context import RunShape, UpdateContext, UpdateInputs
from marl_uav.hdrl.critics import Critics, frozen_copy
from marl_uav.hdrl.factorised_critic import FactorisedCritic
from marl_uav.hdrl.paths import UpdateStats, path_of
from marl_uav.hdrl.qvalues import FactorisedQ, FlatQ, Networks
from marl_uav.hdrl.replay import ReplayBatch
from marl_uav.sim.rng import stream


def torch_seed(seed: int, name: str) -> int:
    """A torch seed from the run's named stream `name`."""
    return int(stream(seed, name).integers(0, 2**63 - 1))


def q_function(critics: Critics | FactorisedCritic, shape: RunShape, cfg: TrainConfig) -> FlatQ | FactorisedQ:
    """The Q-function over `critics`: the factorised one's, or the flat one's (with its
    candidate subsets for the gating step)."""
    if isinstance(critics, FactorisedCritic):
        return FactorisedQ(critics)
    return FlatQ.of(critics, shape.num_gds, shape.max_offload, cfg.update.gating_candidates)


class Learner:
    """The networks, targets and optimisers of one method; `update` is one gradient step on the
    networks of `policy` (trained in place)."""

    def __init__(self, cfg: TrainConfig, shape: RunShape, policy: Policy, critics: Critics | FactorisedCritic) -> None:
        self.cfg, self.policy = cfg, policy
        self.ctx = UpdateContext.of(cfg, shape, path_of(cfg))
        self.nets = Networks(
            policy=policy,
            q=q_function(critics, shape, cfg),
            target_uav=None if policy.uav is None else frozen_copy(policy.uav),
            target_inference=None if policy.inference is None else frozen_copy(policy.inference),
            noise=torch.Generator().manual_seed(torch_seed(cfg.loop.seed, "actor_noise")),
        )
        self.actor_params = policy.parameters()
        self.actor_opt = torch.optim.Adam(self.actor_params, lr=cfg.optim.lr_actor) if self.actor_params else None
        self.critic_opt = torch.optim.Adam(critics.parameters(), lr=cfg.optim.lr_critic)
        self.updates = 0

    @property
    def critics(self) -> nn.Module:
        return self.nets.q.critics

    # -- one update --------------------------------------------------------------------------------
    def update(self, batch: ReplayBatch, lam: float, expl: Exploration, progress: float = 1.0) -> UpdateStats:
        """One gradient step; `progress` = e / 5000 now (the actors' fingerprint)."""
        ctx, nets = self.ctx, self.nets
        s = paths.update_inputs(ctx, batch, lam, progress)
        with torch.no_grad():
            y_GR = paths.targets(ctx, s, nets, expl)
        q_GR, critic_loss = self.critic_step(s, y_GR)
        actor_loss, gating_loss = torch.zeros(()), torch.zeros(())
        if self.actor_opt is not None:
            actor_loss, gating_loss = self.actor_step(*ctx.actor_batch(ctx, s), expl)
        paths.soft_update_targets(nets, self.cfg.optim.tau_critic, self.cfg.optim.tau_actor)
        self.updates += 1
        return paths.update_stats(s, q_GR, y_GR, critic_loss, actor_loss, gating_loss)

    def critic_step(self, s: UpdateInputs, y_GR: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(Q (G, B·N), loss): one Adam step on Σ_g mean (Q_g − y_g)² at the stored joint action."""
        q, loss = paths.critic_loss(self.ctx, s, self.nets, y_GR)
        paths.optimiser_step(self.ctx, self.critic_opt, loss, list(self.critics.parameters()))
        return q, loss

    def actor_step(self, s: UpdateInputs, loss_scale: float, expl: Exploration) -> tuple[torch.Tensor, torch.Tensor]:
        """(actor loss, gating loss): one Adam step of every actor on −Q at the live joint action
        plus the gating step and the residual head's penalty, the critics held fixed."""
        assert self.actor_opt is not None
        self.critics.requires_grad_(False)
        try:
            total, actor_loss, gating_loss = paths.actor_loss(self.ctx, s, self.nets, loss_scale, expl)
            paths.optimiser_step(self.ctx, self.actor_opt, total, self.actor_params)
        finally:
            self.critics.requires_grad_(True)
        return actor_loss, gating_loss

    def critic_inputs(self, batch: ReplayBatch, progress: float | None = None) -> torch.Tensor:
        """(B, N, C) what the critic sees beside ã (`UpdatePath.critic_input`)."""
        return self.ctx.path.critic_input(self.ctx, batch, progress)

    # -- parameters, checkpoints -------------------------------------------------------------------
    def modules(self) -> dict[str, nn.Module]:
        named: dict[str, nn.Module | None] = {
            **self.policy.modules(),
            "critics": self.nets.q.critics,
            "target_uav": self.nets.target_uav,
            "target_inference": self.nets.target_inference,
            "target_critics": self.nets.q.target_critics,
        }
        return {k: v for k, v in named.items() if v is not None}

    def state_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {name: m.state_dict() for name, m in self.modules().items()}
        out["critic_opt"] = self.critic_opt.state_dict()
        if self.actor_opt is not None:
            out["actor_opt"] = self.actor_opt.state_dict()
        out["noise_gen"] = self.nets.noise.get_state()
        out["updates"] = self.updates
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name, m in self.modules().items():
            m.load_state_dict(state[name])
        self.critic_opt.load_state_dict(state["critic_opt"])
        if self.actor_opt is not None:
            self.actor_opt.load_state_dict(state["actor_opt"])
        self.nets.noise.set_state(state["noise_gen"])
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
    return shape.critic_obs_dim + path_of(cfg).critic_extra_dim(shape.schedule)


def heading_dim(cfg: TrainConfig) -> int:
    """Width of θ in the critic's input (1 for the angle, 2 for (cos θ, sin θ))."""
    return path_of(cfg).heading_dim
