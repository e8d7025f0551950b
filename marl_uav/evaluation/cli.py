"""`marl-uav bounds`: every reference row of a scenario on the fixed test episodes, without
training anything, each with its wall time.

Rows: local_only, ceiling, genie, genie_reference_path, greedy_reference_path,
bayes_foresight (all from `reference_points`) and, per d_max, the flight references of
`flight_references`: `flight_bound` (an upper bound on bayes_foresight over every flight within
d_max), `best_found_flight` (the per-episode flight search, a lower bound on the best flight),
`best_fixed_flight_bayes` / `best_fixed_flight_greedy` (one flight for every episode, chosen on
validation episodes). See marl_uav/evaluation/bounds.py and docs/evaluation.md.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from marl_uav.cliargs import add_common, notes_after
from marl_uav.config import load_scenario, scenario_keys
from marl_uav.schema import ConfigError

_HELP = "every reference row (floor, ceiling, genies, greedy, bayes_foresight, flight references) of a scenario"
_DESCRIPTION = (
    "Evaluate the reference rows of a scenario on the fixed test episodes without training: "
    "local-only, ceiling, genie, genie and greedy on the reference path, bayes_foresight "
    "(label-free, knows the flight's channel) and per d_max the flight references: the flight "
    "bound (bayes_foresight on any flight within d_max, bounded above), the best found flight "
    "(a per-episode search) and the best fixed flight (one flight for every episode, chosen on "
    "validation episodes, with bayes_foresight and with greedy), each with its wall time."
)


def register(subparsers: Any) -> None:
    """Add `bounds` to the `marl-uav` subcommands."""
    p = subparsers.add_parser("bounds", help=_HELP, description=_DESCRIPTION)
    add_common(
        p,
        config="scenario YAML (default: the paper's scenario)",
        overrides="override a scenario value",
        example="scenario.channel.model=al_hourani",
    )
    p.add_argument("--episodes", type=int, default=None, help="fixed test episodes (default: evaluation's 200)")
    p.add_argument(
        "--d-max",
        dest="d_max",
        default=None,
        metavar="M[,M...]",
        help="d_max values (m) of the flight reference rows (default: the scenario's)",
    )
    p.add_argument(
        "--search-rounds",
        dest="search_rounds",
        type=int,
        default=None,
        metavar="R",
        help="cross-entropy rounds refining the best found flight after its seeds (default 6; 0: seeds only)",
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_bounds)


def _d_max_list(text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"--d-max: expected comma-separated metres like 400,800, got {text!r}") from None
    if not values or any(not (math.isfinite(v) and v > 0) for v in values):
        raise ConfigError(f"--d-max: every d_max must be a positive number of metres, got {text!r}")
    return values


def bounds_report(
    scenario_path: str | Path | None,
    overrides: list[str],
    episodes: int | None = None,
    d_max: list[float] | None = None,
    search_rounds: int | None = None,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """The rows of `marl-uav bounds` as a JSON-ready dict; `on_row(row)` is called as each row
    is finished (the text output prints it then, so a piped run shows rows as they come)."""
    from marl_uav.config import load_scenario
    from marl_uav.evaluation.bounds import flight_references, reference_points
    from marl_uav.evaluation.config import EvalConfig
    from marl_uav.evaluation.flight_families import flight_families
    from marl_uav.evaluation.metrics import evaluation_world
    from marl_uav.evaluation.trajectory_search import SearchConfig

    cfg = load_scenario(scenario_path, overrides)
    ev = EvalConfig() if episodes is None else EvalConfig(episodes=episodes)
    t0 = time.perf_counter()
    world = evaluation_world(cfg, ev)
    build_s = time.perf_counter() - t0
    wall: dict[str, float] = {}
    res = reference_points(world, episodes=ev.episodes, seed=ev.seed, wall_s=wall)
    rows: list[dict[str, Any]] = []

    def add(row: dict[str, Any]) -> None:
        rows.append(row)
        if on_row is not None:
            on_row(row)

    for name, r in res.items():
        add(_row(name, r.metrics, wall[name]))
    t0 = time.perf_counter()
    flights = flight_families(world)
    families_s = time.perf_counter() - t0
    fixed: dict[str, str] = {}
    checks: list[dict[str, Any]] = []
    search = SearchConfig() if search_rounds is None else SearchConfig(rounds=search_rounds)
    for dm in d_max or [cfg.reward.d_max_m]:
        fw: dict[str, float] = {}
        fr = flight_references(
            world, d_max_m=dm, episodes=ev.episodes, seed=ev.seed, flights=flights, search=search, wall_s=fw
        )
        b = fr["flight_bound"]
        ex = fr["expected_accuracy"]
        add(
            {"name": f"flight_bound@{dm:g}m", "accuracy": b["accuracy"], "expected_accuracy": ex["flight_bound"]}
            | {"upload_failure_share": None, "offload_share": None, "d_dev_max_m": dm, "wall_s": fw["flight_bound"]}
        )
        for name in ("best_found_flight", "best_fixed_flight_bayes", "best_fixed_flight_greedy"):
            row = _row(f"{name}@{dm:g}m", fr[name].metrics, fw[name]) | {"d_max_m": dm}
            add(row | ({"expected_accuracy": ex[name]} if name in ex else {}))
        fixed |= {f"{k}@{dm:g}m": v for k, v in fr["fixed_flight_names"].items()}
        checks.append(_orderings(fr))
    return {
        "scenario": str(scenario_path) if scenario_path is not None else "defaults",
        "overrides": list(overrides),
        "episodes": ev.episodes,
        "seed": ev.seed,
        "split": world.split,
        "world_build_s": build_s,
        "flight_families_s": families_s,
        "search_rounds": search.rounds,
        "rows": rows,
        "fixed_flights": fixed,
        "flight_orderings": checks,
        "total_s": build_s + families_s + sum(r["wall_s"] for r in rows),
    }


def _orderings(fr: dict[str, Any]) -> dict[str, Any]:
    """Per-episode orderings of one d_max's flight references (counts of test episodes)."""
    bound = fr["flight_bound"]["accuracy_B"]
    found = fr["best_found_flight"].accuracy_B
    return {
        "d_max_m": fr["d_max_m"],
        "episodes": int(len(found)),
        "bound_ge_found": int(np.sum(bound >= found)),
        "found_ge_family_best": {f: int(np.sum(found >= v)) for f, v in fr["families"].items()},
        "family_best_accuracy": {f: float(np.mean(v)) for f, v in fr["families"].items()},
        "expected_accuracy": fr["expected_accuracy"],
        "seed_flights": fr["seed_flights"],
    }


def _row(name: str, m: dict[str, Any], wall_s: float) -> dict[str, Any]:
    ok = m["offload_success_ratio"]
    return {
        "name": name,
        "accuracy": m["accuracy"],
        "upload_failure_share": None if ok is None else 1.0 - ok,
        "offload_share": m["offload_share"],
        "d_dev_max_m": m["d_dev_max"],
        "wall_s": wall_s,
    }


def _bounds(args: argparse.Namespace) -> int:
    if args.episodes is not None and args.episodes < 1:
        raise ConfigError(f"--episodes: need at least 1 episode, got {args.episodes}")
    if args.search_rounds is not None and args.search_rounds < 0:
        raise ConfigError(f"--search-rounds: expected 0 or more cross-entropy rounds, got {args.search_rounds}")
    d_max = _d_max_list(args.d_max)
    with notes_after() as held:  # both spellings load; a short one gets its note once it loads
        load_scenario(args.config, scenario_keys(args.overrides, held))
    if args.json:
        report = bounds_report(args.config, args.overrides, args.episodes, d_max, args.search_rounds)
        print(json.dumps(report, indent=2))
        return 0
    from marl_uav.evaluation.config import EvalConfig

    ev = EvalConfig() if args.episodes is None else EvalConfig(episodes=args.episodes)
    print(f"scenario {args.config or 'defaults'} {' '.join(args.overrides)}".rstrip())
    print(f"{ev.episodes} fixed episodes (seed {ev.seed}) on the {ev.split} split")
    print(f"{'row':<32} {'accuracy':>9} {'failed uploads':>15} {'offload share':>14} {'d_dev max':>10} {'wall':>8}")
    sys.stdout.flush()

    def show(r: dict[str, Any]) -> None:
        fail = "—" if r["upload_failure_share"] is None else f"{100 * r['upload_failure_share']:.2f} %"
        share = "—" if r["offload_share"] is None else f"{100 * r['offload_share']:.1f} %"
        line = f"{r['name']:<32} {100 * r['accuracy']:>7.2f} % {fail:>15} {share:>14} "
        print(line + f"{r['d_dev_max_m']:>8.0f} m {r['wall_s']:>6.1f} s", flush=True)

    report = bounds_report(args.config, args.overrides, args.episodes, d_max, args.search_rounds, on_row=show)
    for row, flight in report["fixed_flights"].items():
        print(f"{row}: {flight} (chosen on validation episodes)")
    for c in report["flight_orderings"]:
        n = c["episodes"]
        fam = ", ".join(
            f"{f} {c['found_ge_family_best'][f]}/{n} (its per-episode best {100 * a:.2f} %)"
            for f, a in c["family_best_accuracy"].items()
        )
        print(
            f"@{c['d_max_m']:g}m: flight_bound >= best_found_flight on {c['bound_ge_found']}/{n} episodes; "
            f"best_found_flight >= each family's per-episode best: {fam}"
        )
        ex = ", ".join(f"{k} {100 * v:.2f} %" for k, v in c["expected_accuracy"].items())
        print(f"@{c['d_max_m']:g}m: bayes_foresight's label-free objective (local + expected gain): {ex}")
    print(
        f"total {report['total_s']:.1f} s (world {report['world_build_s']:.1f} s, "
        f"flight families {report['flight_families_s']:.1f} s)"
    )
    return 0
