"""Evaluation (DESIGN §6): fixed test episodes through the batched sim, metrics, bounds, tables.

* `evaluate_team(world, team, episodes=200, seed=...)` -> `EvalResult` (metrics + trajectories);
* `reference_points(world, ...)` -> local-only floor, ceiling, genie, genie on the reference
  path / on a policy's own path;
* `ComparisonTable` (markdown / JSON) and `aggregate_metrics` (mean ± std over seeds);
* `compare_teams` — several teams and all bounds on the same episodes, in one table.

Metric definitions: `marl_uav.evaluation.metrics` and `docs/evaluation.md`.
"""

from marl_uav.evaluation.bounds import (
    BOUNDS,
    headroom,
    reference_points,
    relaxed_world,
    service_deviations,
    with_headroom,
)
from marl_uav.evaluation.compare import Comparison, compare_teams, heuristic_teams
from marl_uav.evaluation.config import EvalConfig
from marl_uav.evaluation.metrics import (
    REQUIRED_METRICS,
    EvalResult,
    compute_metrics,
    eval_episode_seeds,
    evaluate_team,
    evaluation_world,
)
from marl_uav.evaluation.rollout import Rollout, rollout
from marl_uav.evaluation.table import ComparisonTable, aggregate_metrics

__all__ = [
    "BOUNDS",
    "REQUIRED_METRICS",
    "Comparison",
    "ComparisonTable",
    "EvalConfig",
    "EvalResult",
    "Rollout",
    "aggregate_metrics",
    "compare_teams",
    "compute_metrics",
    "eval_episode_seeds",
    "evaluate_team",
    "evaluation_world",
    "headroom",
    "heuristic_teams",
    "reference_points",
    "relaxed_world",
    "rollout",
    "service_deviations",
    "with_headroom",
]
