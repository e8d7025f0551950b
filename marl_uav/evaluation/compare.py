"""Evaluate several teams and the bounds on the same fixed episodes, into one ComparisonTable."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from agents.base import TeamPolicy
from agents.team import build_team
from agents.team_spec import TeamSpec
from marl_uav.evaluation.bounds import reference_points, with_headroom
from marl_uav.evaluation.config import EvalConfig
from marl_uav.evaluation.metrics import EvalResult, evaluate_team
from marl_uav.evaluation.table import ComparisonTable
from marl_uav.sim import World


def heuristic_teams() -> dict[str, TeamPolicy]:
    """Policy-free baselines: the paper's greedy inference on the reference path (FT's flight with
    GI's inference, no learning; the same row as the reference point `greedy_reference_path` of
    `marl-uav evaluate` and `bounds`, by the same name), the same inference with a simple flying
    heuristic (toward the selected GDs while they upload, `ServeSelected`) and an all-random team."""
    specs = {
        "greedy_reference_path": TeamSpec(
            heading="reference_follower", router="greedy_entropy", experts="max_feasible"
        ),
        "serve_greedy": TeamSpec(heading="serve_selected", router="greedy_entropy", experts="max_feasible"),
        "random": TeamSpec(heading="random", router="random", experts="random"),
    }
    return {name: build_team(spec).policy() for name, spec in specs.items()}


@dataclass(frozen=True, eq=False)
class Comparison:
    table: ComparisonTable
    results: dict[str, EvalResult]
    """Per method and per bound (bounds under their own names; `genie_policy_path` of method m
    as `genie_policy_path:m`)."""


def compare_teams(
    world: World,
    teams: Mapping[str, TeamPolicy],
    *,
    episodes: int = EvalConfig.episodes,
    seed: int = EvalConfig.seed,
    policy_path_bounds: bool = True,
    title: str = "",
) -> Comparison:
    """Every team and every bound on the same episodes; each method's metrics get `headroom`, and
    (with `policy_path_bounds`) its own `genie_policy_path` row follows it."""
    bounds = reference_points(world, episodes=episodes, seed=seed)
    results: dict[str, EvalResult] = dict(bounds)
    table = ComparisonTable(title=title)
    for name, team in teams.items():
        res = evaluate_team(world, team, episodes=episodes, seed=seed)
        results[name] = res
        table.add(name, with_headroom(res.metrics, bounds))
        if policy_path_bounds:
            own = reference_points(world, episodes=episodes, seed=seed, policy_trajectories=res.trajectories_BN2)
            results[f"genie_policy_path:{name}"] = own["genie_policy_path"]
            table.add(
                f"genie_policy_path:{name}", with_headroom(own["genie_policy_path"].metrics, bounds), kind="bound"
            )
    for name in ("local_only", "genie_reference_path", "genie", "ceiling"):
        table.add(name, with_headroom(bounds[name].metrics, bounds), kind="bound")
    return Comparison(table=table, results=results)
