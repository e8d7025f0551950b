"""A run directory's team, and its evaluation: the one path behind `marl-uav evaluate`, `marl-uav
run` and `marl-uav sweep`.

* `load_run_dir_config(run_dir)` — the saved `config.yaml`; one written before the team spec
  (with `train.method`) is read as that method's preset team;
* `load_policy(run_dir) -> (RunConfig, TeamPolicy)` — the team for deterministic use
  (explore=False): the trained networks (final `policy.pt`, else the latest readable checkpoint)
  for the learned parts, heuristic parts for the others (`agents.team.build_team`); a file that
  does not match the config is a `CheckpointError` naming it;
* `evaluate_run(run_dir, shared=None)` — that team on the run's fixed test episodes, the
  scenario's reference points (computed, or `shared` ones the caller computed once for several
  runs of the same scenario and episodes) and the genie on the team's own paths.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.base import TeamPolicy
from agents.team import build_team
from agents.trust import allowed_parts
from marl_uav.evaluation.bounds import BOUNDS, genie_on_paths, reference_points, with_headroom
from marl_uav.evaluation.metrics import EvalResult, eval_episode_seeds, evaluate_team, evaluation_world
from marl_uav.schema import ConfigError, from_dict, read_yaml
from marl_uav.sim.world import World
from marl_uav.training.build import build_policy_for
from marl_uav.training.checkpoint import CheckpointError, first_line, load_latest_checkpoint, read_torch_file
from marl_uav.training.config import RunConfig, upgrade_saved_config
from marl_uav.training.rundir import CHECKPOINT, CONFIG, POLICY, PREVIOUS, RunMetrics, read_metrics

LoadFn = Callable[[Path], tuple[Any, Any]]
"""`load_policy(run_dir) -> (RunConfig, TeamPolicy)`."""


def load_run_dir_config(run_dir: str | Path) -> RunConfig:
    """The config a run directory was trained with (pre-team-spec configs upgraded)."""
    path = Path(run_dir) / CONFIG
    if not Path(run_dir).is_dir():
        raise ConfigError(f"{run_dir} is not a run directory (not a directory)")
    if not path.is_file():
        raise ConfigError(f"{run_dir} is not a run directory: no {CONFIG}")
    data = read_yaml(path)
    missing = [f.name for f in dataclasses.fields(RunConfig) if f.name not in data]
    if missing:  # the trainer writes every section: a missing one is a damaged (e.g. truncated) file
        raise ConfigError(
            f"{path}: incomplete run config (no {', '.join(missing)} section); the file is damaged or was not "
            "written by `marl-uav train`"
        )
    try:
        return from_dict(RunConfig, upgrade_saved_config(data, str(path)))
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def load_policy(run_dir: str | Path, *, allow_parts: Sequence[str] | None = None) -> tuple[RunConfig, TeamPolicy]:
    """The team of a run directory for deterministic use (see the module docstring).
    `allow_parts`: the user parts (modules or `pkg.mod:Class`) its config may import
    (`agents.trust`; a run directory alone imports none)."""
    with allowed_parts(allow_parts):
        return _load_policy(Path(run_dir))


def _load_policy(run_dir: Path) -> tuple[RunConfig, TeamPolicy]:
    cfg = load_run_dir_config(run_dir)
    policy_path = run_dir / POLICY
    if not policy_path.exists() and not (run_dir / CHECKPOINT).is_file() and not (run_dir / PREVIOUS).is_file():
        raise ConfigError(
            f"{run_dir} holds no trained policy ({POLICY} or {CHECKPOINT}); for a `marl-uav run` directory "
            "evaluate one of its method subdirectories"
        )
    policy, _ = build_policy_for(cfg)
    if policy_path.exists():
        state = read_torch_file(policy_path, "policy")
        source = policy_path
    else:  # a run killed before its end: the latest checkpoint's learner state holds the actors
        ckpt, source = load_latest_checkpoint(run_dir)
        state = ckpt["learner"]
    for name, m in policy.modules().items():
        if name not in state:
            raise CheckpointError(f"{source}: holds no {name!r} network; it does not match {run_dir / CONFIG}")
        try:
            m.load_state_dict(state[name])
        except (RuntimeError, TypeError, KeyError, AttributeError) as exc:
            raise CheckpointError(
                f"{source}: the {name!r} network does not match {run_dir / CONFIG}: {first_line(exc)}"
            ) from None
        bad = next((p for p, t in m.state_dict().items() if t.is_floating_point() and not t.isfinite().all()), None)
        if bad is not None:  # a NaN policy would only fail deep in the sim ("headings must be finite")
            raise CheckpointError(f"{source}: the {name!r} network's {bad} holds NaN or infinite values")
    return cfg, build_team(cfg.train.team, policy.eval()).policy()


@dataclass(frozen=True, eq=False)
class RunEvaluation:
    """One run's team on its fixed test episodes, with the reference points."""

    cfg: RunConfig
    world: World
    result: EvalResult
    bounds: dict[str, EvalResult]
    """The scenario's reference points and `genie_policy_path` (the genie on this team's paths)."""
    episodes: int
    seed: int
    run_metrics: RunMetrics = field(default_factory=RunMetrics)
    """The run's metrics.json (empty when there is none or it cannot be read)."""

    @property
    def metrics(self) -> dict[str, Any]:
        """The team's metrics with `headroom` (from the local-only and genie accuracies)."""
        return with_headroom(self.result.metrics, self.bounds)

    def record(self) -> dict[str, Any]:
        """What `marl-uav evaluate` adds to metrics.json as `evaluation`."""
        return {
            "method": self.cfg.method,
            "episodes": self.episodes,
            "seed": self.seed,
            "metrics": self.metrics,
            "bounds": {name: b.metrics for name, b in self.bounds.items()},
            # The learning diagnostics over the run's last 100 training episodes (docs/training.md).
            "learning_diagnostics": self.run_metrics.last100,
        }


EVALUATE_STEPS = len(BOUNDS)
"""The steps of `evaluate_run`: the team, the scenario's reference rows, the genie on the team's
paths (`BOUNDS` less the two policy-path rows, plus those two)."""


def evaluate_run(
    run_dir: str | Path,
    *,
    episodes: int | None = None,
    shared: dict[str, EvalResult] | None = None,
    load: LoadFn = load_policy,
    on_step: Callable[[str], None] | None = None,
) -> RunEvaluation:
    """Evaluate the team of `run_dir` (see the module docstring). `shared`: the reference points
    of the same scenario on the same episodes (they do not depend on the team or on what the
    observation shows), to compute them once for several runs. `on_step(name)` is called after
    each of the `EVALUATE_STEPS` steps (progress)."""
    step = on_step or (lambda name: None)
    cfg, team = load(Path(run_dir))
    n = episodes or cfg.eval.episodes
    seed = cfg.eval.seed
    world = evaluation_world(cfg.scenario, cfg.eval)
    res = evaluate_team(world, team, episodes=n, seed=seed)
    step(cfg.method)
    if shared is None:
        shared = reference_points(world, episodes=n, seed=seed, on_row=step)
    own = genie_on_paths(world, res.trajectories_BN2, eval_episode_seeds(seed, n), seed)
    step("genie_policy_path")
    return RunEvaluation(cfg, world, res, {**shared, "genie_policy_path": own}, n, seed, _run_metrics(Path(run_dir)))


def _run_metrics(run_dir: Path) -> RunMetrics:
    """run_dir/metrics.json; empty when it is missing or unreadable (a torn file is reported by the
    write that follows an evaluation, `trainer.merge_metrics`)."""
    try:
        return read_metrics(run_dir)
    except ConfigError:
        return RunMetrics()
