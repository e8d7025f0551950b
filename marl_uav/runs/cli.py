"""`marl-uav train`, `marl-uav evaluate` and `marl-uav run` (the main job).

* `train --config RUN.yaml [--set section.key=value …] --out DIR [--resume]` — one team
  (`train.team`; a team without a learned part is written as is, untrained);
* `evaluate DIR [--json] [--parts]` — the team of DIR on the fixed test episodes, beside the bounds
  (`marl_uav.runs.evaluate.evaluate_run`; `--parts`: the part-swap test, router agreements
  and flight value, `marl_uav.runs.part_swap`); adds `evaluation` to DIR/metrics.json;
* `run [--config …] [--set …] [--out DIR] [--resume]` — train every `run.methods` entry
  (default hdrl_moe, ft, gi) with the same budget, evaluate them beside the heuristic baselines
  and the reference points (local-only, ceiling, genie, genie on a path), print the table, write
  DIR/metrics.json, DIR/comparison.md, DIR/trajectories.png and DIR/training_curve.png.

Each subcommand returns an exit code; ConfigError / TableError become clean errors in
`marl_uav.cli`. Registering imports nothing heavy; each command imports what it runs.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from marl_uav.cliargs import add_common, add_markdown, notes_after, wants_markdown
from marl_uav.config import run_keys
from marl_uav.progress import Steps, bars_wanted
from marl_uav.schema import dump_yaml, read_json

RUN_CONFIG = "run config YAML (sections scenario, train, eval, run; values only); default: the paper's"
RUN_SET = "override a run-config value"
RUN_EXAMPLE = "train.episodes=50"


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "train", help="train one team (HDRL-MoE, a preset or any mix of parts) into a run directory"
    )
    add_common(
        p,
        config=RUN_CONFIG,
        overrides=RUN_SET,
        example=RUN_EXAMPLE,
        out="run directory (created)",
        out_required=True,
        progress=True,
    )
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    p.add_argument(
        "--seeds",
        default=None,
        metavar="S1,S2,…",
        help="train these train.seed values as one population in one process (each bit-identical to its "
        "single run) into --out/seed<S>/",
    )
    p.add_argument(
        "--population-threads",
        type=int,
        default=1,
        metavar="N",
        help="with --seeds: update the members on N threads at once (same results; helps only on idle cores)",
    )
    p.set_defaults(func=_train)

    p = subparsers.add_parser("evaluate", help="evaluate a trained run directory on the fixed test episodes")
    p.add_argument("run_dir", type=Path, help="a directory written by `marl-uav train`")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON instead of a table")
    p.add_argument("--episodes", type=int, default=None, help="override eval.episodes")
    p.add_argument(
        "--parts",
        action="store_true",
        help="also the part-swap test (each learned part against the heuristic in its place), router agreement "
        "with greedy and bayes_foresight, and the flight value (marl_uav.runs.part_swap)",
    )
    add_common(p, progress=True)
    add_markdown(p)
    p.set_defaults(func=_evaluate)

    p = subparsers.add_parser("run", help="the main job: train HDRL-MoE, FT, GI; compare with baselines and bounds")
    add_common(
        p,
        config=RUN_CONFIG,
        overrides=RUN_SET,
        example=RUN_EXAMPLE,
        out="output directory (default runs/run-<UTC time>)",
        progress=True,
    )
    p.add_argument("--resume", action="store_true", help="continue unfinished trainings in --out")
    add_markdown(p)
    p.set_defaults(func=_run)

    p = subparsers.add_parser(
        "config",
        help="list every run-config key with its type, default and documentation",
        description="Every key of the run config (sections scenario, train, eval, run) as `--set` and the "
        "YAML files spell it, with its type, its default and its docstring. KEY: one key, or a section "
        "(e.g. train.team) for the keys under it.",
    )
    p.add_argument("key", nargs="?", default=None, help="a dotted key or section, e.g. train.team.router")
    p.set_defaults(func=_config)


def config_text(key: str | None = None) -> str:
    """What `marl-uav config [KEY]` prints (see its help)."""
    from marl_uav.hdrl.config import canonical_train_key
    from marl_uav.schema import ConfigError, describe_fields
    from marl_uav.training.config import RunConfig

    docs = describe_fields(RunConfig)
    if key is not None:
        key = ".".join(canonical_train_key(key.split(".")))  # the short form `train.episodes` too
        picked = [d for d in docs if d.key == key or d.key.startswith(f"{key}.")]
        if not picked:
            near = sorted({d.key.rsplit(".", 1)[0] for d in docs if d.section or "." not in d.key})
            raise ConfigError(f"config: no key {key!r}; sections: {', '.join(near)}")
        docs = picked
    lines = []
    for d in docs:
        head = f"{d.key}  [section]" if d.section else f"{d.key}  ({d.type}; default: {_yaml_value(d.default)})"
        lines.append(head)
        lines.extend(f"    {line}" for line in d.doc.splitlines())
    return "\n".join(lines)


def _yaml_value(value: Any) -> str:
    import yaml

    return str(yaml.safe_dump(value, default_flow_style=True, width=10**6)).strip().removesuffix("...").strip()


def _config(args: argparse.Namespace) -> int:
    print(config_text(args.key))
    return 0


def _train(args: argparse.Namespace) -> int:
    from marl_uav.runs.plots import draw_run_curve
    from marl_uav.training.config import load_run_config
    from marl_uav.training.rundir import read_metrics
    from marl_uav.training.trainer import train

    with notes_after() as held:
        args.overrides = run_keys(args.overrides, held)
        cfg = load_run_config(args.config, args.overrides)
    if args.seeds is not None:
        return _train_population(args)
    out = train(cfg, args.out, resume=args.resume, progress=bars_wanted(not args.no_progress))
    summary = read_metrics(out)
    if not summary.trained:
        print(
            f"{cfg.method} has no learned part: nothing to train → {out} (evaluate it with `marl-uav evaluate {out}`)"
        )
        return 0
    draw_run_curve(out, cfg.method)
    print(
        f"trained {cfg.method} for {cfg.train.loop.episodes} episodes → {out} "
        f"({summary.episodes_per_s:.1f} episodes/s this session)"
    )
    return 0


def parse_seeds(text: str) -> list[int]:
    """`--seeds 0,1,2` → [0, 1, 2] (distinct integers ≥ 0)."""
    from marl_uav.schema import ConfigError

    try:
        seeds = [int(t) for t in text.split(",")]
    except ValueError:
        raise ConfigError(f"--seeds: expected comma-separated integers like 0,1,2, got {text!r}") from None
    if any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
        raise ConfigError(f"--seeds: expected distinct integers >= 0, got {text!r}")
    return seeds


def _train_population(args: argparse.Namespace) -> int:
    from marl_uav.runs.plots import draw_run_curve
    from marl_uav.training.config import load_run_config
    from marl_uav.training.population import train_population
    from marl_uav.training.rundir import read_metrics

    seeds = parse_seeds(args.seeds)
    cfgs = [load_run_config(args.config, [*args.overrides, f"train.seed={s}"]) for s in seeds]
    outs = train_population(
        cfgs,
        [args.out / f"seed{s}" for s in seeds],
        resume=args.resume,
        progress=bars_wanted(not args.no_progress),
        threads=args.population_threads,
    )
    for out, cfg in zip(outs, cfgs):
        if read_metrics(out).trained:
            draw_run_curve(out, cfg.method)
    print(
        f"trained {cfgs[0].method} × {len(seeds)} seeds for {cfgs[0].train.loop.episodes} episodes → "
        + ", ".join(str(o) for o in outs)
    )
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from marl_uav.evaluation.table import ComparisonTable
    from marl_uav.files import json_text
    from marl_uav.locks import dir_lock
    from marl_uav.schema import ConfigError
    from marl_uav.runs.evaluate import EVALUATE_STEPS, evaluate_run
    from marl_uav.runs.part_swap import part_report
    from marl_uav.training.rundir import METRICS
    from marl_uav.training.trainer import merge_metrics

    if args.episodes is not None and args.episodes < 1:
        raise ConfigError(f"--episodes: must be >= 1, got {args.episodes}")
    steps = Steps(EVALUATE_STEPS, f"evaluate {args.run_dir}", enabled=not args.no_progress)
    try:
        with dir_lock(args.run_dir, "run directory"):  # it writes metrics.json: not while a train writes it
            if (args.run_dir / METRICS).is_file():  # a torn one fails here, before the evaluation's work
                merge_metrics(args.run_dir, {})
            ev = evaluate_run(args.run_dir, episodes=args.episodes, on_step=steps.done).record()
            if args.parts:
                ev["parts"] = part_report(args.run_dir, episodes=args.episodes).to_dict()
            merge_metrics(args.run_dir, {"evaluation": ev})
    finally:
        steps.close()
    if args.json:
        print(json_text(ev), end="")
        return 0
    table = ComparisonTable(title=f"{args.run_dir} on {ev['episodes']} test episodes")
    table.add(ev["method"], ev["metrics"])
    for name, m in ev["bounds"].items():
        table.add(name, m, kind="bound")
    print(table.render(wants_markdown(args)))
    if args.parts:
        print(parts_text(ev["parts"]))
    return 0


def parts_text(parts: dict[str, Any]) -> str:
    """The part report (`PartReport.to_dict`) as lines of points and shares."""
    worth = ", ".join(f"{g} {w:+.2f}" for g, w in parts["worth_points"].items()) or "no learned part"

    def share(x: float | None) -> str:
        return "—" if x is None else f"{x:.2f}"

    on_reward = ", ".join(f"{g} {w:+.3f}" for g, w in parts.get("reward_worth", {}).items()) or "no learned part"
    fit = parts.get("ratio_vs_fit") or {}
    ratios = ", ".join(f"{k.replace('_', ' ')} {share(v)}" for k, v in fit.items()) or "—"
    return (
        f"part swap (points over the heuristic in its place): {worth}\n"
        f"part swap on the reward (inference return per episode): {on_reward}\n"
        f"upload ratios against the flown window: {ratios}\n"
        f"router agreement: greedy {share(parts['greedy_agreement'])}, "
        f"bayes_foresight on the team's flight {share(parts['bayes_agreement'])}\n"
        f"flight value (bayes_foresight on the team's flight − on the reference path): "
        f"{parts['flight_value_points']:+.2f} points"
    )


def _run(args: argparse.Namespace) -> int:
    from marl_uav.locks import dir_lock
    from marl_uav.outputs import removed_on_failure
    from marl_uav.training.config import load_run_config
    from marl_uav.training.rundir import CHECKPOINT, COMPARISON, METRICS, PREVIOUS, TRAINING_CURVE, TRAJECTORIES

    with notes_after() as held:
        cfg = load_run_config(args.config, run_keys(args.overrides, held))
    out = args.out or Path("runs") / time.strftime("run-%Y%m%d-%H%M%S", time.gmtime())
    with (
        dir_lock(out),
        removed_on_failure(out, keep=(CHECKPOINT, PREVIOUS)),
    ):  # a failed run leaves only resumable trainings
        result = main_job(cfg, out, resume=args.resume, progress=bars_wanted(not args.no_progress))
    print(result["markdown"] if wants_markdown(args) else result["text"])
    print(f"results in {out}: {METRICS}, {COMPARISON}, {TRAJECTORIES}, {TRAINING_CURVE}")
    return 0


def main_job(cfg: Any, out: Path, *, resume: bool = False, progress: bool = True) -> dict[str, Any]:
    """Train each of cfg.run.methods with the same budget, evaluate them (`evaluate_run`) beside
    the heuristic baselines and the reference points — computed once — on the same fixed test
    episodes, write the table and the plots."""
    from marl_uav.evaluation.bounds import reference_points, with_headroom
    from marl_uav.evaluation.metrics import evaluate_team, evaluation_world
    from marl_uav.evaluation.table import ComparisonTable
    from marl_uav.evaluation.compare import heuristic_teams
    from marl_uav.files import write_json, write_text_atomic
    from marl_uav.outputs import check_creatable
    from marl_uav.runs.evaluate import evaluate_run
    from marl_uav.runs.plots import plot_training_curve, plot_trajectories, reference_accuracies
    from marl_uav.training.rundir import COMPARISON, CONFIG, LOG, METRICS, TRAINING_CURVE, TRAJECTORIES, read_metrics
    from marl_uav.training.trainer import train

    out = Path(out)
    check_creatable(out)
    ep, seed = cfg.eval.episodes, cfg.eval.seed
    base_world = evaluation_world(cfg.scenario, cfg.eval)
    for method in cfg.run.methods:  # each method's test world (table, split, K) builds before a file is written
        evaluation_world(cfg.with_method(method).scenario, cfg.eval)
    bounds = reference_points(base_world, episodes=ep, seed=seed)
    out.mkdir(parents=True, exist_ok=True)
    dump_yaml(cfg, out / CONFIG)
    table = ComparisonTable(
        title=f"{ep} test episodes, K = {cfg.scenario.num_gds}, U = "
        f"{cfg.scenario.offload.max_offload}, d_max = {cfg.scenario.reward.d_max_m:.0f} m, "
        f"{cfg.train.loop.episodes} training episodes"
    )
    methods: dict[str, Any] = {}
    trajectories, labels, logs = [], [], {}
    for method in cfg.run.methods:
        run_dir = out / method
        train(cfg.with_method(method), run_dir, resume=resume, progress=progress)
        ev = evaluate_run(run_dir, shared=bounds)
        own = ev.bounds["genie_policy_path"]
        table.add(method, ev.metrics)
        table.add(f"genie_policy_path:{method}", with_headroom(own.metrics, bounds), kind="bound")
        training = read_metrics(run_dir).training
        methods[method] = {
            "metrics": ev.metrics,
            "genie_policy_path": own.metrics,
            "training": training,
            "run_dir": str(run_dir),
        }
        trajectories.append(ev.result.trajectories_BN2[0])
        labels.append(method)
        logs[method] = run_dir / LOG
    for name, team in heuristic_teams().items():
        res = evaluate_team(base_world, team, episodes=ep, seed=seed)
        table.add(name, with_headroom(res.metrics, bounds), kind="method")
        methods[name] = {"metrics": with_headroom(res.metrics, bounds), "heuristic": True}
    for name in ("local_only", "genie_reference_path", "genie", "ceiling"):
        table.add(name, with_headroom(bounds[name].metrics, bounds), kind="bound")
    markdown = table.to_markdown()
    write_text_atomic(out / COMPARISON, markdown)
    write_json(
        out / METRICS,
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
        out / TRAJECTORIES,
        title="first test episode: flown paths vs the reference path",
    )
    plot_training_curve(out / "unused", out / TRAINING_CURVE, logs=logs, title="training curves")
    refs = reference_accuracies(out)
    for method, log in logs.items():  # each method's own curve, now with the reference lines
        plot_training_curve(log, log.parent / TRAINING_CURVE, title=method, references=refs)
    return {"markdown": markdown, "text": table.to_text(), "out": out}
