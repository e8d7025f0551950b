"""`marl-uav train`, `marl-uav evaluate` and `marl-uav run` (the main job).

* `train --config RUN.yaml [--set section.key=value …] --out DIR [--resume]` — one method;
* `evaluate DIR [--json]` — the trained policy of DIR on the fixed test episodes, beside the
  bounds; adds `evaluation` to DIR/metrics.json;
* `run [--config …] [--set …] [--out DIR] [--resume]` — train every `run.methods` entry
  (default hdrl_moe, ft, gi) with the same budget, evaluate them beside the heuristic baselines
  and the reference points (local-only, ceiling, genie, genie on a path), print the table, write
  DIR/metrics.json, DIR/comparison.md, DIR/trajectories.png and DIR/training_curve.png.

Each subcommand returns an exit code; ConfigError / TableError become clean errors in
`marl_uav.cli`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from marl_uav.schema import ConfigError, dump_yaml


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("train", help="train one method (HDRL-MoE or a variant) into a run directory")
    _config_args(p)
    p.add_argument("--out", required=True, type=Path, help="run directory (created)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_train)

    p = subparsers.add_parser("evaluate", help="evaluate a trained run directory on the fixed test episodes")
    p.add_argument("run_dir", type=Path, help="a directory written by `marl-uav train`")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON instead of a table")
    p.add_argument("--episodes", type=int, default=None, help="override eval.episodes")
    p.set_defaults(func=_evaluate)

    p = subparsers.add_parser("run", help="the main job: train HDRL-MoE, FT, GI; compare with baselines and bounds")
    _config_args(p)
    p.add_argument("--out", type=Path, default=None, help="output directory (default runs/run-<UTC time>)")
    p.add_argument("--resume", action="store_true", help="continue unfinished trainings in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_run)


def _config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help="run config YAML (sections scenario, train, eval, run; values only); default: the paper's",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override a config value, e.g. --set train.episodes=50 (repeatable)",
    )


def _train(args: argparse.Namespace) -> int:
    from marl_uav.training.config import load_run_config
    from marl_uav.training.trainer import train

    cfg = load_run_config(args.config, args.set)
    out = train(cfg, args.out, resume=args.resume, progress=not args.no_progress)
    summary = json.loads((out / "metrics.json").read_text())["training"]
    print(
        f"trained {cfg.train.method} for {cfg.train.episodes} episodes → {out} "
        f"({summary['episodes_per_s']:.1f} episodes/s this session)"
    )
    return 0


def evaluate_run_dir(run_dir: Path, *, episodes: int | None = None) -> dict[str, Any]:
    """Metrics of DIR's trained team with headroom, and the reference points, on the test split."""
    from marl_uav.evaluation import evaluate_team, evaluation_world, reference_points, with_headroom
    from marl_uav.training.checkpoint import load_policy

    if episodes is not None and episodes < 1:
        raise ConfigError(f"--episodes: must be >= 1, got {episodes}")
    cfg, team = load_policy(run_dir)
    n = episodes or cfg.eval.episodes
    world = evaluation_world(cfg.effective_scenario, cfg.eval)
    res = evaluate_team(world, team, episodes=n, seed=cfg.eval.seed)
    base_world = world if cfg.effective_scenario == cfg.scenario else evaluation_world(cfg.scenario, cfg.eval)
    bounds = reference_points(base_world, episodes=n, seed=cfg.eval.seed, policy_trajectories=res.trajectories_BN2)
    training = (
        json.loads((run_dir / "metrics.json").read_text()).get("training", {})
        if (run_dir / "metrics.json").is_file()
        else {}
    )
    return {
        "method": cfg.train.method,
        "episodes": n,
        "seed": cfg.eval.seed,
        "metrics": with_headroom(res.metrics, bounds),
        "bounds": {name: b.metrics for name, b in bounds.items()},
        # The learning diagnostics of the run's last 100 training episodes (docs/training.md).
        "learning_diagnostics": {k: v for k, v in training.items() if k.startswith("last100_")},
    }


def _evaluate(args: argparse.Namespace) -> int:
    from marl_uav.evaluation import ComparisonTable
    from marl_uav.training.trainer import _merge_metrics

    ev = evaluate_run_dir(args.run_dir, episodes=args.episodes)
    _merge_metrics(args.run_dir, {"evaluation": ev})
    if args.json:
        print(json.dumps(ev, indent=2, default=float))
        return 0
    table = ComparisonTable(title=f"{args.run_dir} on {ev['episodes']} test episodes")
    table.add(ev["method"], ev["metrics"])
    for name, m in ev["bounds"].items():
        table.add(name, m, kind="bound")
    print(table.to_markdown())
    return 0


def _run(args: argparse.Namespace) -> int:
    from marl_uav.outputs import removed_on_failure
    from marl_uav.training.checkpoint import CHECKPOINT, PREVIOUS
    from marl_uav.training.config import load_run_config

    cfg = load_run_config(args.config, args.set)
    out = args.out or Path("runs") / time.strftime("run-%Y%m%d-%H%M%S", time.gmtime())
    with removed_on_failure(out, keep=(CHECKPOINT, PREVIOUS)):  # a failed run leaves only resumable trainings
        result = main_job(cfg, out, resume=args.resume, progress=not args.no_progress)
    print(result["markdown"])
    print(f"results in {out}: metrics.json, comparison.md, trajectories.png, training_curve.png")
    return 0


def main_job(cfg: Any, out: Path, *, resume: bool = False, progress: bool = True) -> dict[str, Any]:
    """Train each of cfg.run.methods with the same budget, evaluate them beside the heuristic
    baselines and the bounds on the same fixed test episodes, write the table and the plots."""
    from marl_uav.evaluation import ComparisonTable, evaluate_team, evaluation_world, reference_points, with_headroom
    from marl_uav.evaluation.compare import heuristic_teams
    from marl_uav.outputs import check_creatable
    from marl_uav.schema import write_json_atomic
    from marl_uav.training.checkpoint import load_policy
    from marl_uav.training.plots import plot_training_curve, plot_trajectories
    from marl_uav.training.trainer import train

    out = Path(out)
    check_creatable(out)
    ep, seed = cfg.eval.episodes, cfg.eval.seed
    base_world = evaluation_world(cfg.scenario, cfg.eval)
    for method in cfg.run.methods:  # each method's test world (table, split, K) builds before a file is written
        evaluation_world(cfg.with_method(method).effective_scenario, cfg.eval)
    bounds = reference_points(base_world, episodes=ep, seed=seed)
    out.mkdir(parents=True, exist_ok=True)
    dump_yaml(cfg, out / "config.yaml")
    table = ComparisonTable(
        title=f"{ep} test episodes, K = {cfg.scenario.num_gds}, U = "
        f"{cfg.scenario.offload.max_offload}, d_max = {cfg.scenario.reward.d_max_m:.0f} m, "
        f"{cfg.train.episodes} training episodes"
    )
    methods: dict[str, Any] = {}
    trajectories, labels, logs = [], [], {}
    for method in cfg.run.methods:
        mcfg = cfg.with_method(method)
        run_dir = out / method
        train(mcfg, run_dir, resume=resume, progress=progress)
        mcfg, team = load_policy(run_dir)
        world = (
            base_world
            if mcfg.effective_scenario == cfg.scenario
            else evaluation_world(mcfg.effective_scenario, cfg.eval)
        )
        res = evaluate_team(world, team, episodes=ep, seed=seed)
        own = reference_points(base_world, episodes=ep, seed=seed, policy_trajectories=res.trajectories_BN2)
        metrics = with_headroom(res.metrics, bounds)
        table.add(method, metrics)
        table.add(f"genie_policy_path:{method}", with_headroom(own["genie_policy_path"].metrics, bounds), kind="bound")
        training = json.loads((run_dir / "metrics.json").read_text()).get("training", {})
        methods[method] = {
            "metrics": metrics,
            "genie_policy_path": own["genie_policy_path"].metrics,
            "training": training,
            "run_dir": str(run_dir),
        }
        trajectories.append(res.trajectories_BN2[0])
        labels.append(method)
        logs[method] = run_dir / "log.csv"
    for name, team in heuristic_teams().items():
        res = evaluate_team(base_world, team, episodes=ep, seed=seed)
        table.add(name, with_headroom(res.metrics, bounds), kind="method")
        methods[name] = {"metrics": with_headroom(res.metrics, bounds), "heuristic": True}
    for name in ("local_only", "genie_reference_path", "genie", "ceiling"):
        table.add(name, with_headroom(bounds[name].metrics, bounds), kind="bound")
    markdown = table.to_markdown()
    (out / "comparison.md").write_text(markdown)
    write_json_atomic(
        out / "metrics.json",
        {
            "table": table.to_dict(),
            "methods": methods,
            "bounds": {name: b.metrics for name, b in bounds.items()},
        },
    )
    plot_trajectories(
        base_world,
        trajectories,
        labels,
        out / "trajectories.png",
        title="first test episode: flown paths vs the reference path",
    )
    plot_training_curve(out / "unused", out / "training_curve.png", logs=logs, title="training curves")
    return {"markdown": markdown, "out": out}
