"""Building a run's networks from its config and world: the acting `Policy`, and the `Learner`
that trains it (critics, targets, optimisers).

Both are initialised from the run's `init` stream, in one fixed order — the UAV actor, the
inference actor, then the critic(s) — so a policy built alone (`build_policy_for`, what
`load_policy` and the transfer use: no critics, no Adam) starts from exactly the weights the
trained run started from.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import torch

from agents.equivariant import EquivariantMoE
from agents.flight_planner import FlightPlanner
from agents.flight_plans import FlightPlan, plain_flights, within_duty
from agents.networks import MoEInference, MonolithicInference, ReferenceFrame, UAVActor
from agents.policy import Policy
from marl_uav.hdrl.config import TrainConfig
from marl_uav.hdrl.context import RunShape
from marl_uav.hdrl.critics import Critics
from marl_uav.hdrl.factorised_critic import CriticSplit, FactorisedCritic, GDGeometry
from marl_uav.hdrl.learner import Learner, critic_input_dim, heading_dim, torch_seed
from marl_uav.hdrl.paths import path_of
from marl_uav.sim.observe import ObsLayout, ratio_fractions
from marl_uav.sim.world import World
from marl_uav.training.config import RunConfig


def build_world(cfg: RunConfig, split: str | None = None) -> World:
    """The world a run trains in (its scenario on the training split)."""
    return World.build(cfg.scenario, split=split or cfg.scenario.data.split)


def reference_frame(world: World) -> ReferenceFrame:
    """What a residual UAV actor knows of its duty: the reference checkpoints and o[n]'s scaling."""
    cfg = world.cfg
    return ReferenceFrame(
        reference_N2=np.asarray(world.ref_xy_N2, dtype=np.float64),
        center_2=np.asarray(cfg.area.center, dtype=np.float64),
        half_2=np.asarray(cfg.area.half_extent, dtype=np.float64),
    )


def run_shape(cfg: RunConfig, world: World) -> RunShape:
    """The sizes and geometry the run's networks are built from."""
    layout = ObsLayout.of(world)
    return RunShape(
        schedule=world.schedule,
        obs_dim=layout.obs_dim,
        critic_obs_dim=layout.state_dim if cfg.train.nets.reads_state else layout.obs_dim,
        num_gds=world.num_gds,
        num_ratios=len(world.ratios_W),
        max_offload=world.cfg.offload.max_offload,
        frame=reference_frame(world),
        gd_geometry=GDGeometry.of(world) if cfg.train.nets.factorised else None,
        ratio_fractions=ratio_fractions(world),
    )


@contextmanager
def init_stream(seed: int) -> Iterator[None]:
    """torch's global generator seeded from the run's `init` stream inside the block (restored after)."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(torch_seed(seed, "init"))
        yield


def build_policy(cfg: TrainConfig, shape: RunShape) -> Policy:
    """The run's acting networks (call inside `init_stream`): a UAV actor where the team learns
    the heading (residual on our update path), an inference actor where it learns the router
    or the experts — monolithic (HDRL), GD-equivariant (`actor_arch`) or the paper's MoE."""
    path, nets = path_of(cfg), cfg.nets
    k, w, h = shape.num_gds, shape.num_ratios, nets.actor_hidden
    uav = None
    if cfg.team.learns_heading:
        uav = UAVActor(shape.obs_dim + 2 * k, h, shape.frame if path.residual_heading else None)
    inference: MoEInference | MonolithicInference | EquivariantMoE | None = None
    if cfg.team.learns_inference and cfg.monolithic:
        inference = MonolithicInference(shape.obs_dim, h, k, w)
    elif cfg.team.learns_inference and nets.equivariant:
        fractions = shape.ratio_fractions if nets.masks_by_outlook else None
        inference = EquivariantMoE(shape.obs_dim, h, k, w, nets.expert_hidden, ratio_fractions=fractions)
    elif cfg.team.learns_inference:
        inference = MoEInference(shape.obs_dim, h, k, w, nets.expert_hidden)
    return Policy(uav=uav, inference=inference, relaxation=path.relaxation)


def build_critics(cfg: TrainConfig, shape: RunShape) -> Critics | FactorisedCritic:
    """The run's critic(s) (call inside `init_stream`, after `build_policy`): the flat one(s) or
    the per-GD factorised one (`critic_arch`)."""
    critic_in = critic_input_dim(cfg, shape)
    if cfg.nets.factorised:
        if shape.gd_geometry is None:
            raise ValueError("train.nets.critic_arch = factorised needs the scenario's GD geometry")
        return FactorisedCritic(
            critic_in,
            CriticSplit(shape.obs_dim).context_dim(critic_in),
            shape.num_ratios,
            cfg.nets.critic_hidden,
            cfg.nets.critic_gd_hidden,
            heading_dim(cfg),
            shape.gd_geometry.feature_width,
        )
    return Critics(
        critic_in,
        cfg.nets.critic_hidden,
        shape.num_gds,
        shape.num_ratios,
        decentralised=cfg.decentralised_critics,
        heading_dim=heading_dim(cfg),
    )


def build_learner(cfg: RunConfig, world: World | None = None) -> tuple[Learner, World]:
    """A run's learner (its `policy` the acting networks) and world, as a training run starts."""
    world = world or build_world(cfg)
    shape = run_shape(cfg, world)
    with init_stream(cfg.train.loop.seed):
        policy = build_policy(cfg.train, shape)
        critics = build_critics(cfg.train, shape)
    policy.plan = build_planner(cfg.train, world)
    return Learner(cfg.train, shape, policy, critics), world


def build_policy_for(cfg: RunConfig, world: World | None = None) -> tuple[Policy, World]:
    """A run's acting networks alone (no critics, no optimisers) and its world: what loading a
    trained policy needs."""
    world = world or build_world(cfg)
    with init_stream(cfg.train.loop.seed):
        policy = build_policy(cfg.train, run_shape(cfg, world))
    policy.plan = build_planner(cfg.train, world)
    return policy, world


def build_planner(cfg: TrainConfig, world: World) -> FlightPlanner | None:
    """The flight planner of a `planned` heading over the plain flights within d_max (no random
    draws: the init stream is untouched), else None."""
    if not cfg.team.plans_heading:
        return None
    plans = [FlightPlan.of(world, name, part) for name, part in plain_flights(world, cfg.plan.plan_grid)]
    return FlightPlanner(within_duty(world, plans), int(cfg.plan.plan_explore * cfg.loop.episodes))
