"""Scoring the flight plans of a `train.team.heading: planned` run at each halving round's end
(`agents.flight_plans.FlightPlanner`).

Each live plan is scored by the run's current team flying it: the router and experts act without
exploration, on `train.plan_eval_episodes` common episodes of the training split (their seeds
come from the run's own `flight-plans` stream, apart from the training episodes'). The score is
the mean return, the same reward the learner maximises, deviation term included. The plans are
compared on the same episodes by a deterministic team, so the comparison is paired and has no
exploration noise. The training episodes' own returns do not serve for this: on the trade-off
scenario their first-round ranking of 32 plans agreed across seeds at a correlation of 0.10–0.28
(docs/results/flight_plans.md).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from agents.flight_planner import FlightPlanner
from agents.team import TeamParts
from marl_uav.evaluation.rollout import rollout
from marl_uav.sim.rng import stream
from marl_uav.sim.world import World
from marl_uav.training.config import RunConfig


def plan_eval_seeds(cfg: RunConfig) -> list[int]:
    """The episode seeds every plan is scored on (fixed for the run)."""
    n = cfg.train.plan.plan_eval_episodes
    return [int(s) for s in stream(cfg.train.loop.seed, "flight-plans").integers(0, 2**63 - 1, size=n)]


def score_plans(world: World, actors: TeamParts, planner: FlightPlanner, seeds: list[int]) -> np.ndarray:
    """Each live plan's mean return with `actors` (deterministic) flying it on `seeds`."""
    frozen = actors.frozen()
    out = []
    for i in planner.live():
        team = dataclasses.replace(frozen, heading_part=planner.part(int(i))).policy()
        out.append(float(rollout(world, team, seeds).reward_BN.sum(axis=1).mean()))
    return np.asarray(out)


def close_due_rounds(cfg: RunConfig, world: World, actors: TeamParts, planner: FlightPlanner, done: int) -> None:
    """Close every halving round that ended before episode `done`, scoring its live plans."""
    while planner.due(done):
        planner.close_round(score_plans(world, actors, planner, plan_eval_seeds(cfg)))
