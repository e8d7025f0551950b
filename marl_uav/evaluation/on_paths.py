"""Teams that re-fly given flights: the genie and bayes_foresight restricted to what is feasible
along them, on the fixed episodes. `marl_uav.evaluation.bounds` builds its path rows from these,
and `marl_uav.evaluation.trajectory_search` scores its candidate flights with `bayes_on_paths`
(so the value a search finds is exactly what the row reports).
"""

from __future__ import annotations

import numpy as np

from agents.base import ComposedTeam, TeamPolicy
from agents.heuristics import (
    BayesForesightTeam,
    ExpectedGain,
    GenieTeam,
    GreedyEntropyRouter,
    LocalOnly,
    TrajectoryReplay,
    trajectory_capacity,
)
from marl_uav.evaluation.metrics import EvalResult
from marl_uav.evaluation.rollout import rollout
from marl_uav.sim import World
from marl_uav.sim.data import EXPECTED_LOSS_BINS, Outcomes
from marl_uav.sim.feasibility import episode_shadowing
from marl_uav.sim.world import EXPECTED_LOSS_SPLIT

GAIN_FIT_SPLIT = EXPECTED_LOSS_SPLIT
"""The split `bayes_foresight`'s expected gains are fitted on: the one `reward.inference =
expected_errors` is fitted on, so the two models of accuracy are the same fit."""
GAIN_BINS = EXPECTED_LOSS_BINS
"""Entropy bins of the expected-gain fit (quantiles of the fitting split: 250 samples a bin on
5,000)."""


def run_team(world: World, team: TeamPolicy, seeds: list[int], seed: int) -> EvalResult:
    """`team` on the episodes `seeds` (reset with `seed`), evaluated without exploration."""
    team.reset(seed)
    return EvalResult.from_rollout(world, rollout(world, team, seeds, explore=False))


def reflown(world: World, trajectories_BN2: np.ndarray, seeds: list[int]) -> np.ndarray:
    """The flights `trajectories_BN2` (one per episode seed) re-flown in the sim by `TrajectoryReplay`."""
    traj = np.asarray(trajectories_BN2, dtype=np.float64)
    if traj.shape[0] != len(seeds):
        raise ValueError(f"policy_trajectories: {traj.shape[0]} trajectories for {len(seeds)} episodes")
    return rollout(world, ComposedTeam(TrajectoryReplay(traj), GreedyEntropyRouter(), LocalOnly()), seeds).traj_BN2


def genie_on_paths(world: World, trajectories_BN2: np.ndarray, seeds: list[int], seed: int) -> EvalResult:
    """The genie restricted to uploads feasible along `trajectories_BN2` (one per episode seed).

    The paths are re-flown with `TrajectoryReplay`; capacities are taken from the re-flown path
    (identical up to rounding), so every upload the genie picks succeeds in the sim."""
    flown = reflown(world, trajectories_BN2, seeds)
    cap = trajectory_capacity(world, flown, episode_shadowing(world, seeds))
    return run_team(world, GenieTeam(heading_part=TrajectoryReplay(flown), capacity_BPK=cap), seeds, seed)


def fitted_gain(world: World) -> ExpectedGain:
    """`bayes_foresight`'s expected gains, fitted on the table's DRL-train split."""
    return ExpectedGain.fit(
        Outcomes.from_split(world.table.split(GAIN_FIT_SPLIT), world.cfg.reward.ce_floor), GAIN_BINS
    )


def bayes_on_paths(
    world: World, trajectories_BN2: np.ndarray, seeds: list[int], seed: int, gain: ExpectedGain | None = None
) -> EvalResult:
    """`BayesForesightTeam` on `trajectories_BN2` (re-flown, as `genie_on_paths`)."""
    flown = reflown(world, trajectories_BN2, seeds)
    cap = trajectory_capacity(world, flown, episode_shadowing(world, seeds))
    team = BayesForesightTeam(gain or fitted_gain(world), cap, heading_part=TrajectoryReplay(flown))
    return run_team(world, team, seeds, seed)
