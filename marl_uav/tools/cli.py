"""`marl-uav scenario` (what the active scenario looks like) and `marl-uav bench` (throughput).

Registering the subcommands imports nothing heavy; each command imports what it needs when it
runs.
"""

from __future__ import annotations

import argparse
import os
import shlex
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from marl_uav.cliargs import add_common, note, notes_after


def register(subparsers: Any) -> None:
    """Add `scenario` and `bench` to the `marl-uav` subcommands."""
    p = subparsers.add_parser(
        "scenario",
        help="print the scenario's geometry, feasibility table and d_max check; save a picture",
        description=(
            "Print the GD positions, the reference path's length, the share of (GD, period) pairs "
            "for which each ratio in Ω is feasible with the UAV on the reference path, and the RMS "
            "deviation a flight needs to serve each GD (does the d_max sweep bind?). Saves a picture "
            "of the scenario. Needs no logit table."
        ),
    )
    add_common(
        p,
        config="scenario YAML (default: the paper's defaults)",
        overrides="override a scenario value",
        example="scenario.gds.count=8",
        out="picture to write (PNG; default runs/scenario.png, beside the other outputs)",
        out_default="runs/scenario.png",
    )
    p.set_defaults(func=_scenario)

    b = subparsers.add_parser(
        "bench",
        help="env and simulator throughput against tic-tac-toe (medians of several runs)",
        description=(
            "Measure AEC agent-turns/s (K = 4, random actions, marl_uav.env()), tic-tac-toe's random-"
            "action turns/s, parallel-env slots/s and batched-core episode-slots/s (B = 1, 64, 1024), "
            "interleaved, and print medians and ratios."
        ),
    )
    b.add_argument("--repeats", type=int, default=5, help="timed runs per figure (median reported; default 5)")
    b.add_argument("--budget", type=float, default=1.0, help="seconds per timed run (default 1.0)")
    b.add_argument("--quick", action="store_true", help="tiny budget (smoke test; figures indicative only)")
    b.add_argument(
        "--section",
        action="append",
        default=None,
        metavar="NAME",
        help="run only this section (repeatable; default: all registered sections)",
    )
    add_common(
        b,
        overrides="override a scenario value of the measurements (scenario.data.table=synthetic is always set first)",
        example="scenario.gds.count=8",
    )
    b.add_argument(
        "--json",
        default=None,
        metavar="PATH",
        help="also write the rows as JSON, with the date, the machine, the load and the command",
    )
    b.add_argument(
        "--markdown",
        default=None,
        metavar="PATH",
        help="also render them as a Markdown page (with --json; docs/results/perf.md is this page)",
    )
    b.add_argument("--note", default="", help="the conditions of the measurement, recorded beside the rows")
    b.set_defaults(func=_bench)


def _scenario(args: argparse.Namespace) -> int:
    from matplotlib.figure import Figure

    from marl_uav.config import load_scenario, scenario_keys
    from marl_uav.envs.render import draw_scenario
    from marl_uav.files import atomic_write
    from marl_uav.palette import gd_label
    from marl_uav.tools.scenario_report import detour_trajectory, geometry_world, report_text, serve_reports

    with notes_after() as held:
        cfg = load_scenario(args.config, scenario_keys(args.overrides, held))
    world = geometry_world(cfg)
    print(report_text(cfg, world))
    out = Path(args.out)
    fig = Figure(figsize=(6, 6), dpi=120)
    ax = fig.add_subplot(1, 1, 1)
    a = cfg.area
    far = max(serve_reports(world), key=lambda r: r.distance_to_path_m)
    detour = detour_trajectory(world, far)
    draw_scenario(
        ax,
        world.gd_xy_K2,
        world.ref_xy_N2,
        [] if detour is None else [detour],
        trajectory_labels=[f"detour serving {gd_label(far.gd)} (d_dev {far.rms_m or 0:.0f} m)"],
        area=(a.x_min, a.x_max, a.y_min, a.y_max),
        title=f"K = {cfg.num_gds}, seed {cfg.seed}, {cfg.path.kind} reference path",
    )
    fig.tight_layout()
    atomic_write(out, lambda tmp: fig.savefig(tmp, format="png"))
    print(f"picture: {out}")
    return 0


def _bench_command(args: argparse.Namespace) -> str:
    """The command line that reproduces this bench (recorded in its JSON and page; the `--note`
    is recorded on its own)."""
    cmd = ["marl-uav", "bench"]
    if args.repeats != 5:
        cmd += ["--repeats", str(args.repeats)]
    if args.budget != 1.0:
        cmd += ["--budget", f"{args.budget:g}"]
    if args.quick:
        cmd.append("--quick")
    for s in args.section or []:
        cmd += ["--section", s]
    for o in args.overrides:
        cmd += ["--set", o]
    if args.json:
        cmd += ["--json", str(args.json)]
    if args.markdown:
        cmd += ["--markdown", str(args.markdown)]
    return shlex.join(cmd)  # --note is recorded beside it, not in it


def _bench(args: argparse.Namespace) -> int:
    from marl_uav.config import scenario_keys
    from marl_uav.files import write_json, write_text_atomic
    from marl_uav.timing import DEFAULT_OVERRIDES, BenchOptions, format_rows
    from marl_uav.tools.bench import bench_payload, load_average, perf_markdown, run

    if args.repeats < 1:
        raise SystemExit("marl-uav bench: error: --repeats must be >= 1")
    if args.budget <= 0:
        raise SystemExit("marl-uav bench: error: --budget must be > 0")
    if args.markdown and not args.json:
        raise SystemExit("marl-uav bench: error: --markdown renders the rows --json writes: give --json PATH too")
    options = BenchOptions(
        repeats=args.repeats,
        budget_s=args.budget,
        quick=args.quick,
        overrides=(*DEFAULT_OVERRIDES, *scenario_keys(args.overrides, note)),
    )
    started = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    before = load_average()
    try:
        rows = run(options, args.section)
    except ValueError as exc:
        raise SystemExit(f"marl-uav bench: error: {exc}") from exc
    print(format_rows(rows))
    payload = bench_payload(
        options, rows, command=_bench_command(args), note=args.note, started_utc=started, load_before=before
    )
    if args.json:
        write_json(Path(args.json), payload)
    if args.markdown:
        md = Path(args.markdown)
        link = os.path.relpath(Path(args.json).resolve(), md.resolve().parent)
        write_text_atomic(md, perf_markdown(payload, json_name=link))
    return 0
