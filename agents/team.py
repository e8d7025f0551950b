"""The one builder from a `TeamSpec` to the parts that act, and how each agent id is driven.

`build_team(spec, policy) -> TeamParts`: for each agent group either a learned network of the
run's `agents.policy.Policy` (its `uav` / `inference` actor) or the heuristic part the spec names. Every path that
acts goes through it:

* the trainer's batched collector — `explore_selection`, `explore_ratios`, `explore_heading`
  (the exploring acting rule of `agents.learned` for learned parts; heuristic parts act
  deterministically and are recorded as one-hots);
* the trainer's AEC collector — `agents(env, noise, expl)`: one `Agent` per agent id (`router`,
  `expert_k`, `uav`), each applying the same rule for its own part only, agent by agent;
* evaluation and `load_policy` — `policy()`: a deterministic `ComposedTeam`;
* deterministic PettingZoo use — `agents(env)`: `agents.aec.part_agents` over `policy()`.

The noise of one decision slot is drawn in a fixed order by the learned parts only: g_ξ (B, K)
for a learned router, then g_ω (B, K, W) for learned experts, then ε (B,) for a learned heading.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.aec import part_agents, rank_scores, sim_of
from agents.base import Agent, ComposedTeam, ExpertPart, HeadingPart, RouterPart
from agents.heuristics import (
    FixedRatio,
    GreedyEntropyRouter,
    MaxFeasibleRatio,
    RandomExperts,
    RandomHeading,
    RandomRouter,
    ReferenceFollower,
    ServeSelected,
)
from agents.learned import (
    Exploration,
    ExplorationNoise,
    LearnedHeading,
    LearnedInference,
    explore_ratios,
    explore_selection,
    heading_mean,
    inference_logits,
    to_action_heading,
)
from agents.networks import InferenceActor, NumpyInference, NumpyUAVActor, UAVActor
from agents.policy import Policy, frozen_inference, frozen_uav
from agents.team_spec import TeamSpec, is_import_path, make_part
from marl_uav.sim.offload import top_u
from marl_uav.sim.schedule import ROUTER, UAV, expert_name
from marl_uav.sim.state import BatchState
from marl_uav.sim.world import World

HEADINGS: dict[str, Callable[[], HeadingPart]] = {
    "reference_follower": ReferenceFollower,
    "serve_selected": ServeSelected,
    "random": RandomHeading,
}
"""Heuristic `uav` parts by their `train.team.heading` name."""
ROUTERS: dict[str, Callable[[], RouterPart]] = {"greedy_entropy": GreedyEntropyRouter, "random": RandomRouter}
"""Heuristic `router` parts by their `train.team.router` name."""
EXPERTS: dict[str, Callable[[], ExpertPart]] = {
    "max_feasible": MaxFeasibleRatio,
    "fixed_max": lambda: FixedRatio(-1),
    "random": RandomExperts,
}
"""Heuristic `expert_k` parts by their `train.team.experts` name."""

Logits = tuple[np.ndarray, np.ndarray]


def _one_hot(idx_BK: np.ndarray, w: int) -> np.ndarray:
    return (idx_BK[..., None] == np.arange(w)).astype(np.float32)


@dataclass
class TeamParts:
    """What acts for a team spec: learned networks where the spec says `learned`, else heuristic
    parts. `uav` / `inference` may be torch actors or their numpy snapshots (`frozen`)."""

    spec: TeamSpec
    uav: UAVActor | NumpyUAVActor | None
    inference: InferenceActor | NumpyInference | None
    heading_part: HeadingPart | None = None
    router_part: RouterPart | None = None
    expert_part: ExpertPart | None = None
    relaxation: str = "softmax"
    """How a learned router's ẑ_ξ is relaxed for the critic (`Policy.relaxation`)."""

    def frozen(self) -> TeamParts:
        """The same parts with the networks replaced by numpy snapshots (fast small-batch acting;
        take one per collection, after the last update)."""
        return TeamParts(
            spec=self.spec,
            uav=frozen_uav(self.uav),
            inference=frozen_inference(self.inference),
            heading_part=self.heading_part,
            router_part=self.router_part,
            expert_part=self.expert_part,
            relaxation=self.relaxation,
        )

    def reset(self, seed: int) -> None:
        """Reseed the heuristic parts that draw (the random ones) for an episode."""
        for part in (self.heading_part, self.router_part, self.expert_part):
            reset = getattr(part, "reset", None)
            if reset is not None:
                reset(seed)

    # -- the exploring rule (training collection) ----------------------------------------------------
    def logits(self, obs_BD: np.ndarray) -> Logits | None:
        """(z_ξ, z_ω) of the inference network at o[n], or None without one."""
        return inference_logits(self.inference, obs_BD) if self.inference is not None else None

    def explore_selection(
        self, world: World, st: BatchState, logits: Logits | None, noise: ExplorationNoise, expl: Exploration
    ) -> tuple[np.ndarray, np.ndarray]:
        """(ξ (B, K) bool, the ẑ_ξ the critic sees (B, K)): relaxed for a learned router, the
        heuristic's hard selection as a one-hot otherwise."""
        u = world.cfg.offload.max_offload
        if self.spec.learns_router:
            assert logits is not None
            return explore_selection(
                logits[0], noise.gumbel(logits[0].shape), tau_xi=expl.tau_xi, max_offload=u, relaxation=self.relaxation
            )
        assert self.router_part is not None
        sel = top_u(self.router_part.scores(world, st, explore=False), u)
        return sel, sel.astype(np.float32)

    def explore_ratios(
        self,
        world: World,
        st: BatchState,
        logits: Logits | None,
        selected_BK: np.ndarray,
        noise: ExplorationNoise,
        expl: Exploration,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(ratio indices (B, K), 0 where not selected; the ẑ_ω the critic sees (B, K, W)):
        relaxed for learned experts, one-hots of the heuristic's indices otherwise."""
        if self.spec.learns_experts:
            assert logits is not None
            return explore_ratios(logits[1], noise.gumbel(logits[1].shape), selected_BK, tau_omega=expl.tau_omega)
        assert self.expert_part is not None
        idx = np.where(selected_BK, self.expert_part.ratio_indices(world, st, selected_BK, explore=False), 0)
        return idx, _one_hot(idx, len(world.ratios_W))

    def explore_heading(
        self, world: World, st: BatchState, uav_obs_BD: np.ndarray, noise: ExplorationNoise, expl: Exploration
    ) -> np.ndarray:
        """θ (B,) as the sim gets it: π_UAV + σ·ε for a learned heading, else the part's heading,
        clipped and rounded to float32 (`to_action_heading`)."""
        if self.uav is not None:
            sigma = math.sqrt(expl.noise_var)
            th = heading_mean(self.uav, uav_obs_BD) + sigma * noise.normal(st.batch)
            return to_action_heading(th, wrap=self.uav.residual)
        assert self.heading_part is not None
        return to_action_heading(self.heading_part.heading(world, st, explore=False))

    # -- deterministic use ---------------------------------------------------------------------------
    def policy(self) -> ComposedTeam:
        """The deterministic team (evaluation, `load_policy`): learned parts act greedily."""
        heading: Any = self.heading_part
        if self.spec.learns_heading:
            heading = LearnedHeading(_need(self.uav, "a UAV actor"))
        inference = (
            LearnedInference(_need(self.inference, "an inference actor")) if self.spec.learns_inference else None
        )
        router: Any = inference if self.spec.learns_router else self.router_part
        experts: Any = inference if self.spec.learns_experts else self.expert_part
        return ComposedTeam(heading, router, experts)

    def agents(
        self, env: Any, noise: ExplorationNoise | None = None, expl: Exploration | None = None
    ) -> tuple[dict[str, Agent], PeriodStash]:
        """agent id → `Agent` for the AEC env `env`, and the stash of the period's decisions.
        act(explore=False) is `policy()`'s part for that agent id (`agents.aec.part_agents`);
        act(explore=True) applies the exploring rule to that agent's part alone (needs `noise`
        and `expl`): the router decides ξ, the first expert to act decides every GD's ratio, the
        uav its heading."""
        det = part_agents(env, *_parts_of(self.policy()))
        stash = PeriodStash()
        out: dict[str, Agent] = {
            ROUTER: TeamAgent(env, ROUTER, self, stash, det[ROUTER], noise, expl),
            UAV: TeamAgent(env, UAV, self, stash, det[UAV], noise, expl),
        }
        for k in range(env.unwrapped.world.num_gds):
            name = expert_name(k)
            out[name] = TeamAgent(env, name, self, stash, det[name], noise, expl)
        return out, stash


def _parts_of(team: ComposedTeam) -> tuple[HeadingPart, RouterPart, ExpertPart]:
    return team.heading_part, team.router, team.experts


def _need(x: Any, what: str) -> Any:
    if x is None:
        raise ValueError(f"this team spec needs {what}")
    return x


def build_team(spec: TeamSpec, policy: Policy | None = None) -> TeamParts:
    """The parts of `spec`: the policy's networks for its learned groups (required there, ignored
    elsewhere), a fresh heuristic part (or the spec's own import-path part) for every other group."""
    policy = policy or Policy()
    uav, inference = policy.uav, policy.inference
    if spec.learns_heading and uav is None:
        raise ValueError("build_team: train.team.heading=learned needs a UAV actor")
    if spec.learns_inference and inference is None:
        raise ValueError("build_team: a learned router or learned experts need an inference actor")
    if spec.plans_heading and policy.plan is None:
        raise ValueError("build_team: train.team.heading=planned needs the policy's flight planner")
    heading: HeadingPart | None = None
    if spec.plans_heading and policy.plan is not None:
        heading = policy.plan.part()
    elif not spec.learns_heading:
        heading = _part(spec, "heading", HEADINGS)
    return TeamParts(
        spec=spec,
        uav=uav if spec.learns_heading else None,
        inference=inference if spec.learns_inference else None,
        heading_part=heading,
        router_part=None if spec.learns_router else _part(spec, "router", ROUTERS),
        expert_part=None if spec.learns_experts else _part(spec, "experts", EXPERTS),
        relaxation=policy.relaxation,
    )


def _part(spec: TeamSpec, group: str, builtin: dict[str, Callable[[], Any]]) -> Any:
    """A fresh part for a non-learned group: the named heuristic, or the import-path class built
    with `<group>_kwargs` (`agents.team_spec.make_part`)."""
    name = getattr(spec, group)
    if is_import_path(name):
        return make_part(group, name, getattr(spec, f"{group}_kwargs"))
    return builtin[name]()


# -- the AEC agents --------------------------------------------------------------------------------
@dataclass
class PeriodStash:
    """The current decision slot's choices, shared by a team's agents (and read by the trainer's
    AEC collector): what the router chose, what the experts chose, and the relaxed vectors."""

    slot: int = -1
    logits: Logits | None = None
    selected_BK: np.ndarray | None = None
    zxi_BK: np.ndarray | None = None
    ratio_idx_BK: np.ndarray | None = None
    zom_BKW: np.ndarray | None = None

    def start(self, slot: int) -> None:
        if self.slot != slot:
            self.slot, self.logits = slot, None
            self.selected_BK = self.zxi_BK = self.ratio_idx_BK = self.zom_BKW = None


@dataclass
class TeamAgent:
    """The `Agent` of one agent id of a `TeamParts` (see `TeamParts.agents`)."""

    env: Any
    agent_id: str
    parts: TeamParts
    stash: PeriodStash
    deterministic: Agent
    noise: ExplorationNoise | None = None
    expl: Exploration | None = None
    _k: int = field(init=False, default=-1)

    def __post_init__(self) -> None:
        if self.agent_id not in (UAV, ROUTER):
            self._k = int(self.agent_id.rsplit("_", 1)[1])

    def reset(self, seed: int) -> None:
        self.parts.reset(seed)
        self.stash.start(-1)
        reset = getattr(self.deterministic, "reset", None)
        if reset is not None:
            reset(seed)

    def _logits(self, observation: np.ndarray) -> Logits | None:
        if self.stash.logits is None:
            self.stash.logits = self.parts.logits(np.asarray(observation, dtype=np.float32)[None])
        return self.stash.logits

    def act(self, observation: np.ndarray, *, explore: bool) -> Any:
        if not explore:
            return self.deterministic.act(observation, explore=False)
        if self.noise is None or self.expl is None:
            raise ValueError(f"{self.agent_id}: explore=True needs the team's agents built with noise and expl")
        world, st = sim_of(self.env)
        s = self.stash
        if self.agent_id == UAV:
            th = self.parts.explore_heading(world, st, np.asarray(observation)[None], self.noise, self.expl)
            return th.astype(np.float32)
        s.start(st.slot)
        if self.agent_id == ROUTER:
            logits = self._logits(observation) if self.parts.spec.learns_router else None
            s.selected_BK, s.zxi_BK = self.parts.explore_selection(world, st, logits, self.noise, self.expl)
            # Scores ranking the selection first (in index order): the env's top-U is the selection.
            return rank_scores(s.selected_BK[0].astype(np.float64))
        if s.selected_BK is None:
            raise RuntimeError(f"{self.agent_id}: acted before the router decided this period")
        if s.ratio_idx_BK is None:
            logits = self._logits(observation) if self.parts.spec.learns_experts else None
            s.ratio_idx_BK, s.zom_BKW = self.parts.explore_ratios(
                world, st, logits, s.selected_BK, self.noise, self.expl
            )
        return int(s.ratio_idx_BK[0, self._k])
