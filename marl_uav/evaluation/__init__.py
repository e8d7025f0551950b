"""Evaluation (DESIGN §6): fixed test episodes through the batched sim, metrics, bounds, tables.

* `evaluate_team(world, team, episodes=200, seed=...)` -> `EvalResult` (metrics + trajectories);
* `reference_points(world, ...)` -> local-only floor, ceiling, genie, genie on the reference
  path / on a policy's own path;
* `ComparisonTable` (markdown / JSON) and `aggregate_metrics` (mean ± std over seeds);
* `compare_teams` — several teams and all bounds on the same episodes, in one table.

Metric definitions: `marl_uav.evaluation.metrics` and `docs/evaluation.md`.

The package's face is lazy (PEP 562): `marl_uav.evaluation.<name>` imports the submodule that
holds it on first use, so importing one submodule (`marl_uav.evaluation.config`, the CLI's
`marl_uav.evaluation.cli`) loads neither the bounds nor torch. The rollout function is
`marl_uav.evaluation.rollout.rollout` (its submodule's name: the face cannot hand on both).
"""

from __future__ import annotations

import importlib
from typing import Any

_WHERE: dict[str, str] = {
    "BOUNDS": "marl_uav.evaluation.bounds",
    "headroom": "marl_uav.evaluation.bounds",
    "reference_points": "marl_uav.evaluation.bounds",
    "relaxed_world": "marl_uav.evaluation.bounds",
    "service_deviations": "marl_uav.evaluation.bounds",
    "with_headroom": "marl_uav.evaluation.bounds",
    "Comparison": "marl_uav.evaluation.compare",
    "compare_teams": "marl_uav.evaluation.compare",
    "heuristic_teams": "marl_uav.evaluation.compare",
    "EvalConfig": "marl_uav.evaluation.config",
    "REQUIRED_METRICS": "marl_uav.evaluation.metrics",
    "EvalResult": "marl_uav.evaluation.metrics",
    "compute_metrics": "marl_uav.evaluation.metrics",
    "eval_episode_seeds": "marl_uav.evaluation.metrics",
    "evaluate_team": "marl_uav.evaluation.metrics",
    "evaluation_world": "marl_uav.evaluation.metrics",
    "Rollout": "marl_uav.evaluation.rollout",
    "ComparisonTable": "marl_uav.evaluation.table",
    "aggregate_metrics": "marl_uav.evaluation.table",
}
"""Each public name → the submodule that defines it."""

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(f"module 'marl_uav.evaluation' has no attribute {name!r}")
