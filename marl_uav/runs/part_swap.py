"""What each learned part of a trained team is worth, and whose decisions its router follows
(issue 21, item 6). For one run directory, on its own evaluation episodes (`eval.split`,
`eval.episodes`, `eval.seed` of the run's config):

* **part swap** — the team as trained, then the same team with one learned part replaced by the
  heuristic it competes with, the other parts kept: the learned router by greedy-entropy's
  (`GreedyEntropyRouter`), the learned experts by GI's max-feasible ratios (`MaxFeasibleRatio`),
  the learned (or planned) heading by the reference-path follower (`ReferenceFollower`; a
  follower declares no plan, so with `outlook_of: plan` the swapped team sees the duty's outlook). A part's *worth* is
  the team's accuracy minus the swapped team's, in points; the issue's bar is worth ≥ −0.1.
* **router agreement** — the share of the team's upload attempts whose GD the heuristic picks
  in the same period: greedy-entropy's top-U entropies (`greedy_agreement`) and
  `bayes_foresight`'s picks with the capacity of the team's *own* flight
  (`bayes_agreement`: the causal router that knows the channel of the flight flown).
* **flight value** — `bayes_foresight` on the team's own flight minus `bayes_foresight` on the
  reference path, in points: what the flight is worth to a router that knows its channel.
* **worth on the reward** — the same swaps scored on the mean inference return per episode
  (the reward's own loss, `reward.inference`): a part can beat its heuristic on the objective it
  was trained on and lose on accuracy (docs/results/reward_alignment.md).
* **ratios against the window** — of the team's upload attempts, the share whose ratio is below
  the largest one the window of its own flight carried (`below_fit`: a larger upload would have
  succeeded), at it (`at_fit`), or above it (`above_fit`: the upload failed).

Label-free except the accuracies themselves. `marl-uav evaluate RUN --parts` prints it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.base import ComposedTeam, TeamPolicy
from agents.heuristics import GreedyEntropyRouter, LocalOnly, MaxFeasibleRatio, ReferenceFollower
from marl_uav.evaluation.bounds import bayes_on_paths, fitted_gain
from marl_uav.evaluation.metrics import EvalResult, agreement, evaluate_team, evaluation_world, ratio_vs_fit
from marl_uav.sim.world import World
from marl_uav.training.config import RunConfig
from marl_uav.runs.evaluate import load_policy

SWAPS: dict[str, tuple[str, Callable[[], Any]]] = {
    "router": ("router", GreedyEntropyRouter),
    "experts": ("experts", MaxFeasibleRatio),
    "heading": ("heading_part", ReferenceFollower),
}
"""Learned group → (the `ComposedTeam` field it fills, the heuristic swapped in)."""


@dataclass(frozen=True, kw_only=True)
class PartReport:
    """The part-swap test, the router's agreement and the flight value of one trained team."""

    accuracy: float
    """The team as trained (fraction of tasks answered correctly)."""
    swapped_accuracy: dict[str, float]
    """Learned group → accuracy with that group replaced by its heuristic (`SWAPS`)."""
    greedy_agreement: float | None
    """Share of the team's attempts on a GD among the period's top-U entropies (None: none)."""
    bayes_agreement: float | None
    """Share of the team's attempts on a GD `bayes_foresight` on the team's flight also uploads."""
    bayes_policy_path: float
    """`bayes_foresight`'s accuracy flying the team's own trajectories."""
    bayes_reference_path: float
    """`bayes_foresight`'s accuracy on the reference path."""
    episodes: int
    reward_inference: float
    """The team's mean inference return per episode (−Σ of the reward's losses)."""
    swapped_reward_inference: dict[str, float]
    """Learned group → the swapped team's mean inference return per episode."""
    ratio_vs_fit: dict[str, float | None]
    """Shares of the attempts below / at / above the largest ratio their flown window carried
    (`marl_uav.evaluation.metrics.ratio_vs_fit`)."""

    @property
    def worth(self) -> dict[str, float]:
        """Learned group → accuracy points it adds over the heuristic in its place."""
        return {g: 100.0 * (self.accuracy - a) for g, a in self.swapped_accuracy.items()}

    @property
    def reward_worth(self) -> dict[str, float]:
        """Learned group → inference return per episode it adds over the heuristic in its place."""
        return {g: self.reward_inference - r for g, r in self.swapped_reward_inference.items()}

    @property
    def flight_value(self) -> float:
        """Points `bayes_foresight` gains on the team's flight over the reference path."""
        return 100.0 * (self.bayes_policy_path - self.bayes_reference_path)

    def to_dict(self) -> dict[str, Any]:
        return {
            **dataclasses.asdict(self),
            "worth_points": self.worth,
            "reward_worth": self.reward_worth,
            "flight_value_points": self.flight_value,
        }


def learned_groups(cfg: RunConfig) -> list[str]:
    """The team's learned groups, in `SWAPS` order."""
    team = cfg.train.team
    flags = {
        "router": team.learns_router,
        "experts": team.learns_experts,
        "heading": team.learns_heading or team.plans_heading,  # a planned flight is chosen in training too
    }
    return [g for g in SWAPS if flags[g]]


def swapped(team: ComposedTeam, group: str) -> ComposedTeam:
    """`team` with `group`'s part replaced by its heuristic (`SWAPS`)."""
    if group not in SWAPS:
        raise ValueError(f"part swap: unknown group {group!r}; expected one of {sorted(SWAPS)}")
    field_name, heuristic = SWAPS[group]
    return dataclasses.replace(team, **{field_name: heuristic()})


def part_report(
    run_dir: str | Path,
    *,
    episodes: int | None = None,
    load: Callable[[Path], tuple[RunConfig, TeamPolicy]] = load_policy,
) -> PartReport:
    """The part-swap test, agreements and flight value of the team in `run_dir` (module docstring)."""
    cfg, team = load(Path(run_dir))
    if not isinstance(team, ComposedTeam):
        raise TypeError(f"part swap: {run_dir} loads a {type(team).__name__}, not a ComposedTeam of parts")
    n = episodes or cfg.eval.episodes
    seed = cfg.eval.seed
    world = evaluation_world(cfg.scenario, cfg.eval)
    res = evaluate_team(world, team, episodes=n, seed=seed)
    seeds = list(res.episode_seeds)
    swaps = {g: _scores(world, swapped(team, g), n, seed) for g in learned_groups(cfg)}
    gain = fitted_gain(world)
    on_own = bayes_on_paths(world, res.trajectories_BN2, seeds, seed, gain)
    follower = ComposedTeam(ReferenceFollower(), GreedyEntropyRouter(), LocalOnly())
    ref = evaluate_team(world, follower, episodes=n, seed=seed).trajectories_BN2
    on_ref = bayes_on_paths(world, ref, seeds, seed, gain)
    ro = res.rollout
    return PartReport(
        accuracy=float(res.metrics["accuracy"]),
        swapped_accuracy={g: a for g, (a, _) in swaps.items()},
        reward_inference=float(res.metrics["reward_inference_mean"]),
        swapped_reward_inference={g: r for g, (_, r) in swaps.items()},
        ratio_vs_fit=ratio_vs_fit(world, ro),
        greedy_agreement=res.metrics["greedy_agreement"],
        bayes_agreement=agreement(ro.offloaded_BPK, on_own.rollout.offloaded_BPK),
        bayes_policy_path=float(on_own.metrics["accuracy"]),
        bayes_reference_path=float(on_ref.metrics["accuracy"]),
        episodes=n,
    )


def _scores(world: World, team: TeamPolicy, episodes: int, seed: int) -> tuple[float, float]:
    """(accuracy, mean inference return per episode) of `team`."""
    res: EvalResult = evaluate_team(world, team, episodes=episodes, seed=seed)
    return float(res.metrics["accuracy"]), float(res.metrics["reward_inference_mean"])
