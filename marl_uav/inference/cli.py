"""`marl-uav prepare` (train the split model, build a logit table), `marl-uav table` (show a
table's provenance and accuracies) and `marl-uav probe-ratios` (UAV accuracy over a grid of ω,
with retrained UAV parts, for a prepared model). Registering the subcommands imports neither torch nor the
training code; `prepare` imports them when it runs.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from marl_uav.cliargs import add_common
from marl_uav.inference.config import default_config_path, load_prepare_config
from marl_uav.inference.datasets import DATASETS, DatasetError
from marl_uav.progress import bars_wanted
from marl_uav.schema import ConfigError


def register(subparsers: Any) -> None:
    """Add `prepare`, `table` and `probe-ratios` to the `marl-uav` subcommands."""
    p = subparsers.add_parser(
        "prepare",
        help="train the split ResNet-18 and build a logit table (resumable)",
        description=(
            "Read a dataset from its standard files, split it 5,000/5,000/1,000/1,000 (seeded), "
            "train the split ResNet-18 (full net, then the UAV part robust to every ratio, then "
            "the local classifier) and write the logit table. Rerunning resumes after the last "
            "finished epoch."
        ),
    )
    p.add_argument("--dataset", choices=DATASETS, default=None, help="dataset (default: the config's, fashion-mnist)")
    p.add_argument("--data-dir", default=None, help="folder holding the dataset files")
    p.add_argument(
        "--work-dir",
        default=None,
        help="checkpoints, model.pt and resolved config (default <out stem>_work/ beside --out)",
    )
    add_common(
        p,
        config="PrepareConfig YAML (default configs/prepare/<dataset>.yaml when present)",
        overrides="override a prepare-config value",
        example="epochs_full=2",
        out="table path (default runs/prepare/<dataset>/table.npz)",
        progress=True,
    )
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default=None, help="torch device")
    p.add_argument("--restart", action="store_true", help="ignore an existing checkpoint")
    p.set_defaults(func=_prepare)

    t = subparsers.add_parser(
        "table",
        help="print a logit table's provenance and accuracies",
        description="Validate a logit table and print its provenance, per-split and per-ratio accuracy.",
    )
    t.add_argument(
        "path",
        nargs="?",
        default=None,
        help="table .npz, `shipped`, `shipped_low_ratio` or `synthetic` (default: every shipped table)",
    )
    t.add_argument("--json", action="store_true", help="print JSON")
    t.set_defaults(func=_table)

    q = subparsers.add_parser(
        "probe-ratios",
        help="UAV accuracy over a grid of ω for a prepared model, with retrained UAV parts",
        description=(
            "Score the model a `prepare` work directory holds at every ratio of a grid on the "
            "DRL-train, validation and test splits, with the paired change (samples gained / lost, "
            "exact sign test) between the ratios it was trained on; --retrain Ω' retrains the UAV "
            "part from the full-network snapshot with prepare's own robust stage on Ω' (one ratio "
            "= a model dedicated to it) and scores it the same way."
        ),
    )
    q.add_argument(
        "work_dir", help="the work directory `marl-uav prepare` wrote (model.pt, after_full.pt, prepare_config.yaml)"
    )
    q.add_argument(
        "--grid",
        default=None,
        metavar="LIST",
        help="comma-separated ratios in (0, 1] (default 0.05,0.1,0.2,0.3,0.4,0.55,0.7,1)",
    )
    q.add_argument(
        "--retrain",
        action="append",
        default=[],
        metavar="LIST",
        help="comma-separated ratio set to retrain the UAV part on (repeatable)",
    )
    q.add_argument("--json", action="store_true", help="print JSON")
    add_common(q, out="also write the JSON report here (write-then-rename)")
    q.set_defaults(func=_probe)


def _prepare(args: argparse.Namespace) -> int:
    overrides = list(args.overrides)
    dataset = args.dataset
    config_path = args.config
    if config_path is None:
        config_path = default_config_path(dataset or "fashion-mnist")
    if dataset is not None:
        overrides.insert(0, f"dataset={dataset}")
    if args.data_dir is not None:
        overrides.append(f"data_dir={json.dumps(args.data_dir)}")
    if args.device is not None:
        overrides.append(f"device={args.device}")
    cfg = load_prepare_config(config_path, overrides)
    out = Path(args.out) if args.out else Path("runs") / "prepare" / cfg.dataset.replace("-", "_") / "table.npz"
    from marl_uav.inference.train import prepare

    try:
        res = prepare(
            cfg, out, work_dir=args.work_dir, progress=bars_wanted(not args.no_progress), restart=args.restart
        )
    except DatasetError as exc:
        print(f"marl-uav prepare: error: {exc}", file=sys.stderr)
        return 2
    _print_summary(res.provenance, str(res.table_path))
    print(f"train {res.train_seconds:.0f} s, table {res.table_seconds:.0f} s")
    return 0


def _fmt(v: float) -> str:
    return "n/a" if isinstance(v, float) and math.isnan(v) else f"{100 * v:.2f}%"


def _print_summary(prov: dict[str, Any], source: str) -> None:
    metrics = prov.get("metrics", {})
    print(f"logit table {source}")
    for key in (
        "dataset",
        "table_version",
        "split_seed",
        "feature_dim",
        "feature_shape",
        "model_hash",
        "train_seconds",
        "table_seconds",
        "device",
        "created_utc",
    ):
        if key in prov:
            print(f"  {key}: {prov[key]}")
    for name, m in metrics.items():
        uav = ", ".join(f"ω={r}: {_fmt(a)}" for r, a in m["uav_accuracy"].items())
        print(
            f"  {name} ({m['samples']} samples): local {_fmt(m['local_accuracy'])}; UAV {uav}; "
            f"entropy AUROC for local errors {m['local_entropy_auroc']:.3f}"
        )
        steps = m.get("uav_ratio_steps", [])
        if steps:
            from marl_uav.inference.build import format_step

            print("    UAV ω steps (samples gained / lost, sign-test p): " + "; ".join(map(format_step, steps)))


def _table(args: argparse.Namespace) -> int:
    from marl_uav.logits.table import SHIPPED_TABLES

    if args.path is not None:
        report = _table_report(args.path)
        if args.json:
            print(json.dumps(report, indent=2, sort_keys=True))
        else:
            _print_table_report(report)
        return 0
    reports = {name: _table_report(name) for name in SHIPPED_TABLES}
    if args.json:
        print(json.dumps(reports, indent=2, sort_keys=True))
    else:
        for i, (name, report) in enumerate(reports.items()):
            print(("\n" if i else "") + f"== {name} ==")
            _print_table_report(report)
    return 0


def _table_report(spec: str) -> dict[str, Any]:
    from marl_uav.inference.build import table_metrics
    from marl_uav.logits.resolve import resolve_table
    from marl_uav.logits.table import SHIPPED_TABLES, LogitTable, shipped_table_path

    if spec == "synthetic":
        from marl_uav.logits.synthetic import synthetic_table

        table = synthetic_table()
    elif spec in SHIPPED_TABLES:
        path = shipped_table_path(spec)
        table = (
            resolve_table(spec, ratios=LogitTable.load(path).ratios)
            if path.is_file()
            else resolve_table(spec, ratios=())
        )
    else:
        table = LogitTable.load(spec)
    prov = dict(table.provenance)
    prov["metrics"] = table_metrics(table)  # recomputed from the stored values
    return {"source": table.source, "ratios": list(table.ratios), "provenance": prov}


def _print_table_report(report: dict[str, Any]) -> None:
    print(f"ratios Ω∖{{0}}: {report['ratios']}")
    _print_summary(report["provenance"], report["source"])


def _ratio_list(text: str, what: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"{what}: expected comma-separated numbers like 0.2,0.4, got {text!r}") from None


def _probe(args: argparse.Namespace) -> int:
    from marl_uav.files import write_json
    from marl_uav.inference.probe import DEFAULT_GRID, format_report, probe_ratios

    grid = _ratio_list(args.grid, "--grid") if args.grid else list(DEFAULT_GRID)
    retrain = [_ratio_list(r, "--retrain") for r in args.retrain]
    try:
        report = probe_ratios(args.work_dir, grid, retrain, log=lambda m: print(m, file=sys.stderr))
    except DatasetError as exc:
        print(f"marl-uav probe-ratios: error: {exc}", file=sys.stderr)
        return 2
    if args.out:
        write_json(Path(args.out), report)
    print(json.dumps(report, indent=2) if args.json else format_report(report))
    return 0
