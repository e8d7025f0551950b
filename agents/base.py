"""The two ways to decide in marl_uav.

* `Agent` — the PettingZoo-facing protocol: one agent id, `act(observation, explore=...)`.
  Any mapping agent-id → Agent drives the AEC env (see `agents.aec`).
* Batched parts — the fast path used by collectors and evaluation: they see the simulator's
  `World` and `BatchState` for B episodes at once (heuristics and bounds may read privileged
  state such as rates or labels; learned parts read only the observation vectors).
  A `TeamPolicy` is three parts — heading (uav), router, experts — so ablations swap one part
  (a doctest, run by tests/test_team.py):

  >>> from agents.aec import run_aec_episode, team_agents
  >>> from agents.heuristics import GreedyEntropyRouter, MaxFeasibleRatio, ReferenceFollower
  >>> import marl_uav
  >>> team = ComposedTeam(heading_part=ReferenceFollower(), router=GreedyEntropyRouter(), experts=MaxFeasibleRatio())
  >>> env = marl_uav.env(overrides=["data.table=synthetic", "data.synthetic_samples=200"])
  >>> episode = run_aec_episode(env, team_agents(env, team), seed=0)
  >>> 0.0 <= episode.metrics["accuracy"] <= 1.0 and episode.metrics["reward"] == episode.total_reward
  True

  A learned part goes in the same way (e.g. `heading_part=agents.learned.LearnedHeading(actor)`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from marl_uav.sim.offload import top_u
from marl_uav.sim.state import BatchState
from marl_uav.sim.world import World


@runtime_checkable
class Agent(Protocol):
    """A PettingZoo agent: maps its observation to an action in its action space."""

    def act(self, observation: np.ndarray, *, explore: bool) -> Any: ...


class HeadingPart(Protocol):
    """Decides the UAV headings θ_B (rad, in [−π, π]) every slot."""

    def heading(self, world: World, st: BatchState, *, explore: bool) -> np.ndarray: ...


class RouterPart(Protocol):
    """Scores GDs at a decision slot; the env/sim takes the top-U (ties by index)."""

    def scores(self, world: World, st: BatchState, *, explore: bool) -> np.ndarray: ...


class ExpertPart(Protocol):
    """Picks each selected GD's ratio index into Ω at a decision slot (unselected: ignored)."""

    def ratio_indices(self, world: World, st: BatchState, selected_BK: np.ndarray, *, explore: bool) -> np.ndarray: ...


class TeamPolicy(Protocol):
    """All decisions for B episodes: the period's (ξ, ratio indices) and each slot's headings."""

    def reset(self, seed: int) -> None: ...

    def decide(self, world: World, st: BatchState, *, explore: bool) -> tuple[np.ndarray, np.ndarray]: ...

    def heading(self, world: World, st: BatchState, *, explore: bool) -> np.ndarray: ...


@dataclass
class ComposedTeam:
    """A team from three swappable parts. A part may also implement `reset(seed)`."""

    heading_part: HeadingPart
    router: RouterPart
    experts: ExpertPart

    def reset(self, seed: int) -> None:
        for part in (self.heading_part, self.router, self.experts):
            reset = getattr(part, "reset", None)
            if reset is not None:
                reset(seed)

    def decide(self, world: World, st: BatchState, *, explore: bool) -> tuple[np.ndarray, np.ndarray]:
        selected = top_u(self.router.scores(world, st, explore=explore), world.cfg.offload.max_offload)
        idx = self.experts.ratio_indices(world, st, selected, explore=explore)
        return selected, np.where(selected, idx, 0)

    def heading(self, world: World, st: BatchState, *, explore: bool) -> np.ndarray:
        return self.heading_part.heading(world, st, explore=explore)
