"""`marl-uav prepare` (train the split model, build a logit table) and `marl-uav table` (show a
table's provenance and accuracies). Registering the subcommands imports neither torch nor the
training code; `prepare` imports them when it runs.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from marl_uav.inference.config import default_config_path, load_prepare_config
from marl_uav.inference.datasets import DATASETS, DatasetError


def register(subparsers: Any) -> None:
    """Add `prepare` and `table` to the `marl-uav` subcommands."""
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
    p.add_argument("--dataset", choices=DATASETS, default=None,
                   help="dataset (default: the config's, fashion-mnist)")
    p.add_argument("--data-dir", default=None, help="folder holding the dataset files")
    p.add_argument("--out", default=None,
                   help="table path (default runs/prepare/<dataset>/table.npz)")
    p.add_argument("--work-dir", default=None,
                   help="checkpoints, model.pt and resolved config (default <out stem>_work/ beside --out)")
    p.add_argument("--config", default=None,
                   help="PrepareConfig YAML (default configs/prepare/<dataset>.yaml when present)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, e.g. --set epochs_full=2 (repeatable)")
    p.add_argument("--device", choices=("auto", "cpu", "cuda"), default=None, help="torch device")
    p.add_argument("--restart", action="store_true", help="ignore an existing checkpoint")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=_prepare)

    t = subparsers.add_parser(
        "table",
        help="print a logit table's provenance and accuracies",
        description="Validate a logit table and print its provenance, per-split and per-ratio accuracy.",
    )
    t.add_argument("path", nargs="?", default="shipped",
                   help="table .npz, `shipped` (default) or `synthetic`")
    t.add_argument("--json", action="store_true", help="print JSON")
    t.set_defaults(func=_table)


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
        res = prepare(cfg, out, work_dir=args.work_dir, progress=not args.no_progress, restart=args.restart)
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
    for key in ("dataset", "table_version", "split_seed", "feature_dim", "feature_shape",
                "model_hash", "train_seconds", "table_seconds", "device", "created_utc"):
        if key in prov:
            print(f"  {key}: {prov[key]}")
    for name, m in metrics.items():
        uav = ", ".join(f"ω={r}: {_fmt(a)}" for r, a in m["uav_accuracy"].items())
        print(
            f"  {name} ({m['samples']} samples): local {_fmt(m['local_accuracy'])}; UAV {uav}; "
            f"entropy AUROC for local errors {m['local_entropy_auroc']:.3f}"
        )


def _table(args: argparse.Namespace) -> int:
    from marl_uav.inference.build import table_metrics
    from marl_uav.inference.table import LogitTable, resolve_table, shipped_table_path

    spec = args.path
    if spec == "synthetic":
        from marl_uav.inference.synthetic import synthetic_table

        table = synthetic_table()
    else:
        table = LogitTable.load(shipped_table_path() if spec == "shipped" else spec)
        if spec == "shipped":
            table = resolve_table("shipped", ratios=table.ratios)
    prov = dict(table.provenance)
    prov["metrics"] = table_metrics(table)  # recomputed from the stored values
    if args.json:
        report = {"source": table.source, "ratios": list(table.ratios), "provenance": prov}
        print(json.dumps(report, indent=2, sort_keys=True))
    else:
        print(f"ratios Ω∖{{0}}: {list(table.ratios)}")
        _print_summary(prov, table.source)
    return 0
