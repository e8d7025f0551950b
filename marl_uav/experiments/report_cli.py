"""`marl-uav report`: a sweep folder as `docs/results/<experiment>.{json,md}` (marl_uav.experiments.report)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from marl_uav.schema import ConfigError


def _report(args: argparse.Namespace) -> int:
    from marl_uav.experiments.report import write_report

    sweep = Path(args.sweep)
    if not (sweep / "experiment.yaml").is_file():
        raise ConfigError(f"--sweep: {sweep} is not a sweep folder (no experiment.yaml; run `marl-uav sweep` first)")
    if args.wall_min is not None and not args.wall_min > 0:
        raise ConfigError(f"--wall-min: expected the sweep's wall time in minutes (> 0), got {args.wall_min}")
    path = write_report(sweep, args.out, wall_s=None if args.wall_min is None else 60 * args.wall_min,
                        bounds=not args.no_bounds)  # fmt: skip
    print(f"wrote {path} and {path.with_suffix('.md')}")
    return 0


def register(subparsers: Any) -> None:
    """Add `report` to the `marl-uav` subcommands."""
    p = subparsers.add_parser(
        "report",
        help="a sweep's results with the trajectory bound, curves, flights and the paper's numbers",
        description="Write <out>/<experiment>.json and .md from a sweep folder: the sweep's tables, the "
        "trajectory bound per grid point (cached in the sweep folder), binned training curves, convergence "
        "episodes, seed-0 test flights, the compute and the paper's numbers.",
    )
    p.add_argument("--sweep", required=True, help="the sweep folder (`marl-uav sweep --out`)")
    p.add_argument("--out", default="docs/results", help="folder of the report files (default: docs/results)")
    p.add_argument("--wall-min", dest="wall_min", type=float, default=None,
                   help="the sweep's measured wall time in minutes (recorded beside the summed compute)")  # fmt: skip
    p.add_argument("--no-bounds", action="store_true", help="skip the trajectory bound rows not yet cached")
    p.set_defaults(func=_report)
