"""`marl-uav sweep` (multi-seed experiments) and `marl-uav plot` (figures from their results)."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

from marl_uav.cliargs import add_common, notes_after
from marl_uav.config import run_keys
from marl_uav.progress import bars_wanted
from marl_uav.schema import ConfigError


def _command(args: argparse.Namespace) -> list[str]:
    """The command that reproduces this sweep (recorded in its results)."""
    cmd = ["marl-uav", "sweep", "--config", str(args.config)]
    if args.out:
        cmd += ["--out", str(args.out)]
    for s in args.overrides:
        cmd += ["--set", s]
    if args.workers != 1:
        cmd += ["--workers", str(args.workers)]
    if args.backend != "local":
        cmd += ["--backend", args.backend]
    if args.cpus_per_run != 1.0:
        cmd += ["--cpus-per-run", f"{args.cpus_per_run:g}"]
    if args.population:
        cmd += ["--population"]
    if args.population_threads != 1:
        cmd += ["--population-threads", str(args.population_threads)]
    if args.population_size is not None:
        cmd += ["--population-size", str(args.population_size)]
    return cmd


def _sweep(args: argparse.Namespace) -> int:
    from marl_uav.experiments.config import load_experiment
    from marl_uav.experiments.runner import plan_runs, run_sweep

    with notes_after() as held:
        args.overrides = run_keys(args.overrides, held)
        exp, path = load_experiment(args.config)
    out = Path(args.out) if args.out else Path("runs") / exp.name
    if args.dry_run:
        from marl_uav.training.config import load_run_config

        specs = plan_runs(exp, args.overrides)
        for spec in specs:  # a dry run checks what a run would: the base file and every run's config
            load_run_config(spec.base, list(spec.overrides))
        for spec in specs:
            print(spec.run_id, " ".join(spec.overrides))
        return 0
    command = shlex.join(_command(args))
    try:
        results = run_sweep(
            exp,
            out,
            workers=args.workers,
            backend=args.backend,
            extra_overrides=args.overrides,
            command=command,
            progress=bars_wanted(not args.no_progress),
            cpus_per_run=args.cpus_per_run,
            population=args.population,
            population_threads=args.population_threads,
            population_size=args.population_size,
        )
    except RuntimeError as exc:
        from marl_uav.experiments.ray_backend import SweepFailed

        if not isinstance(exc, SweepFailed):
            raise
        print(f"marl-uav sweep: error: {exc}", file=sys.stderr)
        return 1
    print(f"results: {results} and {results.with_suffix('.md')}")
    print(results.with_suffix(".md").read_text())
    return 0


def _plot(args: argparse.Namespace) -> int:
    from marl_uav.runs.plots import plot

    target = args.target if args.target is not None else args.results
    if target is None or (args.target is not None and args.results is not None):
        raise ConfigError("plot: give one directory or results file: marl-uav plot DIR (or --results FILE)")
    for p in plot(target, args.out, axis=args.axis, group=args.group):
        print(p)
    return 0


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="train and evaluate methods x seeds x grid points (resumable), aggregate mean ± std",
        description="Run an experiment file (configs/experiments/*.yaml): every (method, grid point, seed) is "
        "trained, evaluated on the fixed test episodes with all bounds, and aggregated into results.json / "
        "results.md. Finished runs are skipped, so re-running resumes.",
    )
    add_common(
        p,
        config="experiment YAML, e.g. configs/experiments/default_table.yaml",
        config_required=True,
        overrides="run-config override for every run, applied last",
        example="train.episodes=20",
        out="sweep directory (default runs/<experiment name>)",
        progress=True,
    )
    p.add_argument(
        "--workers", type=int, default=1, help="parallel runs: local processes, or Ray tasks in flight (default 1)"
    )
    p.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local process pool or Ray (a local instance, or the cluster RAY_ADDRESS names)",
    )
    p.add_argument("--cpus-per-run", type=float, default=1.0, help="Ray: CPUs each run's task reserves (default 1)")
    p.add_argument(
        "--population",
        action="store_true",
        help="train the runs that differ only in seed (or d_max, exploration schedule) as one "
        "population each, one process and one sim batch (bit-identical results; --workers N runs N "
        "populations at a time)",
    )
    p.add_argument(
        "--population-threads",
        type=int,
        default=1,
        metavar="N",
        help="with --population: update a population's members on N threads at once (same results; "
        "helps only on idle cores)",
    )
    p.add_argument(
        "--population-size",
        type=int,
        default=None,
        metavar="N",
        help="with --population: at most N members per population (a larger group is cut into "
        "near-equal ones, so --workers can share it out)",
    )
    p.add_argument("--dry-run", action="store_true", help="list the runs and their overrides, run nothing")
    p.set_defaults(func=_sweep)

    q = subparsers.add_parser(
        "plot",
        help="figures (PNG) of a training run, a `marl-uav run` directory or a sweep",
        description="A run directory: its training curve (the methods of a `marl-uav run` directory overlaid). "
        "A sweep: accuracy vs the first grid axis and per-GD offloading success bars.",
    )
    q.add_argument("target", nargs="?", default=None, help="a run directory, a sweep directory or its results.json")
    q.add_argument("--results", default=None, help="a sweep's results.json (or its directory); same as TARGET")
    add_common(q, out="folder for the PNGs (default: beside the results file)")
    q.add_argument("--axis", default=None, help="grid key for the x axis (default: the first)")
    q.add_argument("--group", default=None, help="grid point label for the per-GD bars (default: d_max_m=800)")
    q.set_defaults(func=_plot)
