"""What an update's steps read: the run's fixed context, its networks, and one mini-batch.

* `UpdateContext` (frozen): the shapes (K, |Ω|, U), the slot index, the GD geometry, the team's
  flags, the chosen update path (`UpdatePath`) and, for each switch of the config, the one
  function that implements its value (`relax_xi`, `head_features`, `mask_gradient`,
  `router_gradient`, `actor_batch`, `clip`). It is built once, by `UpdateContext.of`, the one
  place where a config's modes are read: a step calls what the context holds, it never asks
  which mode is on.
* (`marl_uav.hdrl.qvalues.Networks` is what a step reads of the networks: the acting networks,
  the Q-function, the target actors and the actor-noise generator.)
* `UpdateInputs`: one mini-batch with the rewards and critic inputs its path computes.

Every step is a plain function `(ctx, inputs, nets, …)` (`marl_uav.hdrl.paths`), so nothing in
this package takes the `Learner`; it only composes them (`marl_uav.hdrl.learner`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import torch
from torch import nn

from agents.learned import Exploration
from agents.networks import ReferenceFrame
from agents.policy import Relaxation
from marl_uav.hdrl.config import TrainConfig
from marl_uav.hdrl.critics import HEAD_FEATURES, HEADING_DIMS
from marl_uav.hdrl.factorised_critic import CriticSplit, GDGeometry
from marl_uav.hdrl.relax import relaxed_top_k
from marl_uav.hdrl.replay import ReplayBatch
from marl_uav.hdrl.slots import SlotIndex
from marl_uav.sim.schedule import Schedule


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
        """The same for the first `count` episodes (`train.update.actor_gd_rows`)."""
        return UpdateInputs(
            batch=self.batch.head(count),
            r_BN=self.r_BN[:count],
            cobs_BNC=self.cobs_BNC[:count],
            cobs_now_BNC=self.cobs_now_BNC[:count],
            gd_RKF=None if self.gd_RKF is None else self.gd_RKF[: count * periods],
        )


Decision = tuple[torch.Tensor, torch.Tensor, torch.Tensor]
"""(ẑ_ξ (B, J, K), ẑ_ω (B, J, K, W), expert mask (B, J, K)) at J slots."""


CriticInput = Callable[["UpdateContext", ReplayBatch, "float | None"], torch.Tensor]
TargetDecision = Callable[["UpdateContext", ReplayBatch, "nn.Module | None", torch.Tensor, Exploration], Decision]
ActorMask = Callable[["UpdateContext", ReplayBatch, torch.Tensor, torch.Tensor], torch.Tensor]


@dataclass(frozen=True, kw_only=True)
class UpdatePath:
    """One composition of the update's steps (`train.update.update_path`; the table is
    `marl_uav.hdrl.paths.PATHS`): each field is the one function (or value) the path uses for
    that step."""

    name: str
    relaxation: Relaxation
    """How ẑ_ξ relaxes the U-subset, in the collector and in the actor loss."""
    heading_encoding: Literal["angle", "unit"]
    """How the critic sees θ: the angle (paper) or (cos θ, sin θ) (`head_features`, `heading_dim`)."""
    residual_heading: bool
    """θ = wrap(β + π·tanh f(o)) around the duty path's direction (else π·tanh f(o))."""
    bootstrap: Literal["one_step", "period"]
    """Where targets bootstrap (`SlotIndex`)."""
    critic_input: CriticInput
    critic_extra_dim: Callable[[Schedule], int]
    fingerprint: bool
    """The critic reads the replayed episodes' fingerprints (the trainer stamps them)."""
    rewards: Callable[[ReplayBatch, float], torch.Tensor]
    target_decision: TargetDecision
    actor_mask: ActorMask

    @property
    def heading_dim(self) -> int:
        """Width of θ in the critic's input (1 for the angle, 2 for (cos θ, sin θ))."""
        return HEADING_DIMS[self.heading_encoding]

    @property
    def head_features(self) -> Callable[[torch.Tensor], torch.Tensor]:
        """θ as the critic sees it."""
        return HEAD_FEATURES[self.heading_encoding]


# -- the functions that implement a config switch's values (chosen once, in `UpdateContext.of`) ----
def softmax_xi(u: int, scores: torch.Tensor, tau: float) -> torch.Tensor:
    """The paper's ẑ_ξ: one K-way softmax of the (perturbed) gating scores."""
    return torch.softmax(scores / tau, dim=-1)


def relaxed_top_u_xi(u: int, scores: torch.Tensor, tau: float) -> torch.Tensor:
    """Our ẑ_ξ: the relaxed top-U of the (perturbed) gating scores."""
    return relaxed_top_k(scores, u, tau)


RELAX_XI: dict[Relaxation, Callable[[int, torch.Tensor, float], torch.Tensor]] = {
    "softmax": softmax_xi,
    "relaxed_topk": relaxed_top_u_xi,
}


def stored_mask_gradient(mask: torch.Tensor, zx: torch.Tensor) -> torch.Tensor:
    """The expert mask as it is: the gating learns only through ẑ_ξ (`gating_gradient: relaxed`)."""
    return mask


def straight_through_mask(mask: torch.Tensor, zx: torch.Tensor) -> torch.Tensor:
    """Forward value = the hard ξ (experts stay masked); backward also reaches the gating
    through the mask: ∂Q/∂ξ_k = Σ_j ∂Q/∂(ξẑ_ω)_kj · ẑ_ω,kj (`gating_gradient: straight_through`)."""
    return mask + zx - zx.detach()


def router_by_actor(zx: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """ẑ_ξ and the mask carry the actor loss's gradient to the router (`router_update: actor_and_gating`)."""
    return zx, mask


def router_by_gating(zx: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The router learns from the gating step alone: ẑ_ξ and the mask enter the actor loss
    detached (`router_update: gating`)."""
    return zx.detach(), mask.detach()


def whole_batch(ctx: UpdateContext, s: UpdateInputs) -> tuple[UpdateInputs, float]:
    """The actor step works on the whole mini-batch (scale 1)."""
    return s, 1.0


def row_budget(rows: int, ctx: UpdateContext, s: UpdateInputs) -> tuple[UpdateInputs, float]:
    """The actor step works on the mini-batch's first episodes within `rows` per-GD rows (at
    least one), its loss scaled by B / their count so that it estimates the whole batch's; the
    whole batch where it fits (`train.update.actor_gd_rows`)."""
    b = s.r_BN.shape[0]
    p = ctx.index.num_periods
    if rows >= b * p * ctx.k:
        return s, 1.0
    count = max(1, rows // (p * ctx.k))
    return s.head(count, p), b / count


def no_clip(params: list[nn.Parameter]) -> None:
    """Gradients as they are (`train.optim.grad_clip: 0`, the paper's)."""


def clip_norm(limit: float, params: list[nn.Parameter]) -> None:
    """The global gradient norm clipped to `limit`."""
    nn.utils.clip_grad_norm_(params, limit)


@dataclass(frozen=True, eq=False, kw_only=True)
class UpdateContext:
    """Everything a step reads that stays fixed for a run."""

    k: int
    w: int
    u: int
    index: SlotIndex
    frame: ReferenceFrame
    gd_geometry: GDGeometry | None
    split: CriticSplit
    masked: bool
    """The experts are masked by ξ (an MoE inference network; a monolithic one is not)."""
    learns_router: bool
    learns_experts: bool
    gating_weight: float
    """The gating step's weight (0: no step)."""
    residual_penalty: float
    """The residual UAV head's penalty weight (0: none)."""
    gating_candidates: int
    gating_rows: int
    path: UpdatePath
    relax_xi: Callable[[torch.Tensor, float], torch.Tensor]
    """ẑ_ξ from (perturbed) gating scores at temperature τ (`UpdatePath.relaxation`)."""
    mask_gradient: Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
    router_gradient: Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]
    actor_batch: Callable[[UpdateContext, UpdateInputs], tuple[UpdateInputs, float]]
    clip: Callable[[list[nn.Parameter]], None]

    @classmethod
    def of(cls, cfg: TrainConfig, shape: RunShape, path: UpdatePath) -> UpdateContext:
        """The context of a run: where each of the config's switches picks its function."""
        up, team = cfg.update, cfg.team
        masked = not cfg.monolithic
        rows = up.actor_gd_rows
        return cls(
            k=shape.num_gds,
            w=shape.num_ratios,
            u=shape.max_offload,
            index=SlotIndex(shape.schedule, gamma=cfg.optim.gamma, target=path.bootstrap),
            frame=shape.frame,
            gd_geometry=shape.gd_geometry,
            split=CriticSplit(shape.obs_dim),
            masked=masked,
            learns_router=team.learns_router,
            learns_experts=team.learns_experts,
            gating_weight=up.gating_weight,
            residual_penalty=up.residual_penalty,
            gating_candidates=up.gating_candidates,
            gating_rows=up.gating_rows,
            path=path,
            relax_xi=functools.partial(RELAX_XI[path.relaxation], shape.max_offload),
            mask_gradient=straight_through_mask if masked and up.straight_through else stored_mask_gradient,
            router_gradient=router_by_gating if up.router_by_gating_alone else router_by_actor,
            actor_batch=whole_batch if rows is None else functools.partial(row_budget, rows),
            clip=no_clip if cfg.optim.grad_clip <= 0 else functools.partial(clip_norm, cfg.optim.grad_clip),
        )

    def decision_gd_features(self, obs_BND: torch.Tensor) -> torch.Tensor:
        """(B·P, K, F) the GDs' own features at each period's decision slot (factorised critic)."""
        assert self.gd_geometry is not None
        b = obs_BND.shape[0]
        return self.gd_geometry.features(obs_BND[:, self.index.decision_P].reshape(b * self.index.num_periods, -1))
