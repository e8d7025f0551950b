"""`marl-uav report`: a finished (or partly finished) sweep as a committed result — what
`docs/results/<experiment>.{json,md}` hold and what `analysis/section_v.ipynb` draws.

Beside the sweep's own tables (`results.json`: each method's mean ± std over seeds, the genie on
each policy's flight, the scenario bounds local-only / genie / ceiling / greedy and
`bayes_foresight` on the reference path) the report adds, per grid point:

- the **flight references** at the point's d_max (`marl_uav.evaluation.bounds.flight_references`):
  `flight_bound` (an upper bound on `bayes_foresight` over every flight within d_max),
  `best_found_flight` (`bayes_foresight` on the best flight a per-episode search finds, with
  hindsight of the episode: a lower bound on the best flight's value) and
  `best_fixed_flight_bayes` / `_greedy` (one plain flight for every episode, chosen on validation
  episodes: causal, a flight a policy can fly) — computed once per scenario and cached in the
  sweep folder (`report_cache.json`); `refresh_flight_references` recomputes them for a committed
  report without its sweep folder;
- per run: the training curve binned to 50 episodes (reward, accuracy), the **convergence
  episode** (Fig. 5: the first episode whose 100-episode moving-average reward covers 95 % of the
  way from the first 100 episodes' mean to the last 500's) and, for seed 0, the first three test
  flights (Fig. 4), and its parameter hash, so the markdown can say which runs at later grid
  points are bit-identical to the first point's (a d_max that never binds trains the same policy);
- the compute: the sum of the runs' train + evaluation seconds (each run is one thread; a
  population member's share of its population's wall time) and, when given, the sweep's wall time;
- the paper's numbers for the experiment (`paper_values`).

The markdown has the tables and the comparisons a reader of §V looks for (gaps to HDRL-MoE per
grid point beside the paper's, Table IV per GD, Table V per K, Table III per setting).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from marl_uav.config import ScenarioConfig
from marl_uav.evaluation.bounds import flight_references, headroom
from marl_uav.evaluation.config import EvalConfig
from marl_uav.evaluation.metrics import convergence_episode, evaluation_world
from marl_uav.evaluation.table import ComparisonTable
from marl_uav.experiments.claims import paired
from marl_uav.experiments.config import ExperimentConfig, load_experiment
from marl_uav.experiments.paper_values import paper_values
from marl_uav.experiments.runner import (
    TRAJECTORIES,
    _yaml_value,
    collect_records,
    default_config,
    grid_label,
    group_tables,
)
from marl_uav.files import write_json, write_text_atomic
from marl_uav.palette import gd_label
from marl_uav.schema import from_dict, read_json, read_yaml, to_dict
from marl_uav.training.rundir import LOG, log_columns, read_metrics

CACHE = "report_cache.json"
AGGREGATE_KEYS = (
    "accuracy",
    "accuracy_per_gd",
    "offload_success_ratio_per_gd",
    "offload_success_ratio_mean",
    "offload_share",
    "offload_share_per_gd",
    "d_dev_mean",
    "d_dev_max",
    "greedy_agreement",
    "served_distance_m",
    "reward_mean",
)
SUMMARY_KEYS = ("accuracy", "offload_success_ratio_mean", "offload_share", "d_dev_mean", "d_dev_max")
BIN = 50
"""Episodes per bin of the committed training curves."""
FLIGHT_REFERENCES_MAX_K = 16
"""The flight references are skipped above this K (the search's seed tours grow as K²; none of
the paper's K > 16 claims needs them)."""
FLIGHT_ROWS = ("flight_bound", "best_found_flight", "best_fixed_flight_bayes", "best_fixed_flight_greedy")
"""The flight reference rows of every report table (bound kind), in this order."""
FLIGHT_CACHE_VERSION = "flight_references/2"
"""Part of the cache key: entries of another version (the old trajectory bound) are not reused."""
_GROUP_KEYS = ("fixed_flights", "expected_accuracy", "wall_s")
"""What a report group keeps of its flight references beside the table rows."""


def _log(train_dir: Path) -> dict[str, np.ndarray] | None:
    return log_columns(train_dir / LOG, ("episode", "reward", "accuracy")) or None


def _binned(x: np.ndarray) -> list[float]:
    n = len(x) // BIN
    return [round(float(v), 5) for v in x[: n * BIN].reshape(n, BIN).mean(axis=1)]


def run_extras(run_dir: Path, seed: int) -> dict[str, Any]:
    """Training curve, convergence episode, the last-100-episode learning diagnostics and (seed 0)
    the first three test flights of one run."""
    out: dict[str, Any] = {}
    log = _log(run_dir / "train")
    if log is not None and len(log["episode"]) == int(log["episode"][-1]) + 1:  # one row per episode
        out["curve"] = {"bin": BIN, "reward": _binned(log["reward"]), "accuracy": _binned(log["accuracy"])}
        out["convergence_episode"] = convergence_episode(log["reward"])
    metrics = read_metrics(run_dir / "train")
    if metrics.data:  # the learning diagnostics over the last 100 training episodes
        keep = ("wall_s_this_session", "parameter_hash")
        out["training"] = {k: v for k, v in metrics.training.items() if k in metrics.last100 or k in keep}
    traj = run_dir / TRAJECTORIES
    if seed == 0 and traj.is_file():
        with np.load(traj) as z:
            out["flights"] = np.round(z["policy"][:3], 1).tolist()
            out["reference"] = np.round(z["reference"], 1).tolist()
            out["gd_xy"] = np.round(z["gd_xy"], 1).tolist()
    return out


def flight_reference_rows(scenario: Any, eval_cfg: Any) -> dict[str, Any] | None:
    """The flight references of one scenario + evaluation config, JSON-ready: `rows` (row name →
    metrics), `fixed_flights` (which family flight each fixed row flies), `expected_accuracy`
    (bayes_foresight's label-free objective of the bound and of each bayes row, the reference
    path's included) and `wall_s` per row; None where K > FLIGHT_REFERENCES_MAX_K."""

    if scenario.gds.count > FLIGHT_REFERENCES_MAX_K:
        return None
    wall: dict[str, float] = {}
    fr = flight_references(
        evaluation_world(scenario, eval_cfg), episodes=eval_cfg.episodes, seed=eval_cfg.seed, wall_s=wall
    )
    b = fr["flight_bound"]
    rows = {
        "flight_bound": {
            "accuracy": b["accuracy"],
            "expected_accuracy": b["expected_accuracy"],
            "d_max_m": b["d_max_m"],
        }
    }
    rows |= {name: fr[name].metrics for name in FLIGHT_ROWS[1:]}
    return {
        "rows": rows,
        "fixed_flights": fr["fixed_flight_names"],
        "expected_accuracy": fr["expected_accuracy"],
        "wall_s": wall,
    }


def _cache_key(scenario: dict[str, Any], eval_cfg: dict[str, Any]) -> str:
    keep = {"scenario": scenario, "eval": eval_cfg, "version": FLIGHT_CACHE_VERSION}
    return hashlib.sha256(json.dumps(keep, sort_keys=True).encode()).hexdigest()[:16]


def _cached_rows(
    cache: dict[str, Any], scenario: dict[str, Any], eval_cfg: dict[str, Any], compute: bool
) -> dict[str, Any] | None:

    key = _cache_key(scenario, eval_cfg)
    if key not in cache and compute:
        cache[key] = flight_reference_rows(from_dict(ScenarioConfig, scenario), from_dict(EvalConfig, eval_cfg))
    out: dict[str, Any] | None = cache.get(key)
    return out


def flight_references_of(records: list[dict[str, Any]], sweep_dir: Path, *, compute: bool = True) -> dict[str, Any]:
    """Per group label: `flight_reference_rows` (cached in `report_cache.json`, keyed by the
    scenario + evaluation config), or None where skipped or not computed."""
    cache_path = sweep_dir / CACHE
    cache: dict[str, Any] = json.loads(cache_path.read_text()) if cache_path.is_file() else {}
    out: dict[str, Any] = {}
    for rec in records:
        label = rec["group"]
        if label not in out:
            out[label] = _cached_rows(cache, rec["config"]["scenario"], rec["config"]["eval"], compute)
            write_json(cache_path, cache)
    return out


def _flight_table(refs: dict[str, Any], local_accuracy: float | None, genie_accuracy: float | None) -> Any:
    """The flight reference rows as a ComparisonTable (headroom from the group's local / genie)."""

    table = ComparisonTable()
    for name in FLIGHT_ROWS:
        m = dict(refs["rows"][name])
        if local_accuracy is not None and genie_accuracy is not None:
            m["headroom"] = headroom(m["accuracy"], local_accuracy, genie_accuracy)
        table.add(name, m, kind="bound")
    return table


def _fmt(cell: dict[str, Any] | None, scale: float = 100.0, digits: int = 2) -> str:
    if not cell or cell.get("mean") is None:
        return "—"
    return f"{scale * cell['mean']:.{digits}f} ± {scale * cell['std']:.{digits}f}"


def _acc(table: dict[str, Any], name: str) -> dict[str, Any] | None:
    for row in table["rows"]:
        if row["name"] == name:
            cell: dict[str, Any] = row["cells"]["accuracy"]
            return cell
    return None


def _pivot_md(data: dict[str, Any], methods: Sequence[str], extra_rows: Sequence[str] = ()) -> list[str]:
    groups = data["groups"]
    md = ["| | " + " | ".join(g["label"] for g in groups) + " |", "|---|" + "---:|" * len(groups)]
    for name in [*methods, *extra_rows]:
        cells = [_fmt(_acc(g["table"], name)) for g in groups]
        if any(c != "—" for c in cells):
            md.append(f"| {name} | " + " | ".join(cells) + " |")
    return md


def _gaps_md(data: dict[str, Any], methods: Sequence[str]) -> list[str]:
    groups = data["groups"]
    md = [
        "HDRL-MoE minus each method (points, paired by seed, mean ± std):",
        "",
        "| | " + " | ".join(g["label"] for g in groups) + " |",
        "|---|" + "---:|" * len(groups),
    ]
    for m in methods:
        if m == "hdrl_moe":
            continue
        cells = []
        for g in groups:
            gap = paired(data, "hdrl_moe", m, g["grid"])
            cells.append("—" if gap is None else f"{gap['mean']:+.2f} ± {gap['std']:.2f}")
        md.append(f"| − {m} | " + " | ".join(cells) + " |")
    return md


def _success_md(data: dict[str, Any], group: str, methods: Sequence[str]) -> list[str]:
    g = next((g for g in data["groups"] if g["label"] == group), None)
    if g is None:
        return []
    rows = {r["name"]: r for r in g["table"]["rows"]}
    k = max((len(r["metrics"]["offload_success_ratio_per_gd"]) for r in data["runs"]), default=0)
    paper = data["paper"].get("table4", {}).get("rows", {})
    md = [
        f"Successful-offload ratio per GD (%), {group} (Table IV; mean over seeds; the paper's in brackets "
        "where it has the method, K = 4):",
        "",
        "| method | " + " | ".join(gd_label(i) for i in range(k)) + " | mean | offload share per GD (%) |",
        "|---|" + "---:|" * (k + 1) + "---|",
    ]
    for m in methods:
        if m not in rows:
            continue
        agg = rows[m]["aggregate"]
        per = agg.get("offload_success_ratio_per_gd") or []
        cells = []
        for i in range(k):
            c = per[i] if i < len(per) else None
            v = "—" if not c or c.get("mean") is None else f"{100 * c['mean']:.2f}"
            if m in paper and k == 4:
                v += f" ({paper[m][i]:.2f})"
            cells.append(v)
        mean = agg.get("offload_success_ratio_mean")
        mv = "—" if not mean or mean.get("mean") is None else f"{100 * mean['mean']:.2f}"
        if m in paper and k == 4:
            mv += f" ({paper[m][4]:.2f})"
        share = agg.get("offload_share_per_gd") or []
        sh = " / ".join("—" if not c or c.get("mean") is None else f"{100 * c['mean']:.0f}" for c in share)
        md.append(f"| {m} | " + " | ".join(cells) + f" | {mv} | {sh} |")
    return md


def _convergence_md(data: dict[str, Any]) -> list[str]:
    md = [
        "Convergence (Fig. 5): episode at which the 100-episode moving-average training reward covers 95 % of the "
        "way from the first 100 episodes to the last 500 (mean ± std over seeds):",
        "",
        "| | " + " | ".join(g["label"] for g in data["groups"]) + " |",
        "|---|" + "---:|" * len(data["groups"]),
    ]
    for m in data["experiment_config"]["methods"]:
        cells = []
        for g in data["groups"]:
            eps = [
                r["convergence_episode"]
                for r in data["runs"]
                if r["group"] == g["label"] and r["method"] == m and r.get("convergence_episode") is not None
            ]
            cells.append("—" if not eps else f"{np.mean(eps):.0f} ± {np.std(eps, ddof=1) if len(eps) > 1 else 0:.0f}")
        md.append(f"| {m} | " + " | ".join(cells) + " |")
    return md


def identical_runs(data: dict[str, Any]) -> dict[str, dict[str, dict[int, bool]]]:
    """Per method and grid point after the first, per seed: whether its run ends with the same
    parameter hash as the same seed's run at the first grid point — the same policy, bit for bit
    (a run without a logged hash, or whose twin has none, is not compared)."""

    def h(r: dict[str, Any]) -> str | None:
        return r.get("training", {}).get("parameter_hash")

    if not data["groups"]:
        return {}
    ref = data["groups"][0]["label"]
    first = {(r["method"], r["seed"]): h(r) for r in data["runs"] if r["group"] == ref}
    out: dict[str, dict[str, dict[int, bool]]] = {}
    for r in data["runs"]:
        twin = first.get((r["method"], r["seed"]))
        if r["group"] != ref and h(r) is not None and twin is not None:
            out.setdefault(r["method"], {}).setdefault(r["group"], {})[r["seed"]] = h(r) == twin
    return out


def _identical_md(data: dict[str, Any], methods: Sequence[str]) -> list[str]:
    """Markdown: how many of each method's runs per grid point are bit-identical to the first
    point's; nothing when none is (different settings train different policies, as expected)."""
    same = identical_runs(data)
    if not any(any(seeds.values()) for per in same.values() for seeds in per.values()):
        return []
    labels = [g["label"] for g in data["groups"]][1:]
    lines = [
        f"Runs that end with the same parameters as their seed's run at {data['groups'][0]['label']} "
        "(the same parameter hash: the same policy, bit for bit):",
        "",
        "| method | " + " | ".join(labels) + " |",
        "|---|" + "---:|" * len(labels),
    ]
    for m in methods:
        per = same.get(m, {})
        cells = [f"{sum(per[lb].values())} of {len(per[lb])}" if lb in per else "—" for lb in labels]
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return lines


def build_report(
    sweep_dir: str | Path,
    *,
    command: str | None = None,
    wall_s: float | None = None,
    bounds: bool = True,
    experiment: str | Path | None = None,
) -> dict[str, Any]:
    """The report of a sweep folder as a JSON-ready dict (see the module docstring). `experiment`:
    the experiment file whose plan the report follows (its grid points and planned runs), for a
    sweep run in parts; default the sweep folder's `experiment.yaml` (the last part run)."""
    sweep_dir = Path(sweep_dir)
    if experiment is not None:
        exp = load_experiment(experiment)[0]
        exp_dict = read_yaml(experiment)
    else:
        exp = from_dict(ExperimentConfig, read_yaml(sweep_dir / "experiment.yaml"))
        exp_dict = read_yaml(sweep_dir / "experiment.yaml")
    records = sorted(collect_records(sweep_dir), key=lambda r: r["run_id"])
    if not records:
        raise FileNotFoundError(f"{sweep_dir}: no finished run (runs/*/result.json) to report")
    tables = group_tables(exp, records)
    fr = flight_references_of(records, sweep_dir, compute=bounds)
    groups = []
    for point in exp.grid_points():
        label = grid_label(point)
        if not any(r["group"] == label for r in records):
            continue
        refs = fr.get(label)
        if refs is not None:
            for name in FLIGHT_ROWS:
                tables[label].add(name, refs["rows"][name], kind="bound")
        table = tables[label].to_dict()
        for row in table["rows"]:  # the aggregate keeps what the report and the notebook read
            row["aggregate"] = {k: v for k, v in row["aggregate"].items() if k in AGGREGATE_KEYS}
        groups.append(
            {
                "label": label,
                "grid": point,
                "table": table,
                "flight_references": None if refs is None else {k: refs[k] for k in _GROUP_KEYS},
                "markdown": tables[label].to_markdown(),
            }
        )
    runs = []
    for r in records:
        extra = run_extras(sweep_dir / "runs" / r["run_id"], r["seed"])
        own = r["bounds"].get("genie_policy_path")  # the scenario bounds are the group table's rows
        runs.append(
            {k: r[k] for k in ("run_id", "method", "seed", "group", "grid", "metrics", "train_s", "eval_s")}
            | {"genie_policy_path": None if own is None else {k: own[k] for k in SUMMARY_KEYS if k in own}}
            | {"population_members": r.get("population_members", 1)}
            | extra
        )
    # one core-second per wall second of a run; a population's wall is shared by its members
    compute_s = math.fsum(r["train_s"] / r.get("population_members", 1) + r["eval_s"] for r in records)
    return {
        "experiment": exp.name,
        "description": exp.description,
        "command": command or f"marl-uav sweep --config configs/experiments/{exp.name}.yaml --workers 2",
        "experiment_config": exp_dict | {"base": _base_name(exp.base)},
        "seeds": list(exp.seeds),
        "runs_finished": len(records),
        "runs_planned": len(exp.methods) * len(exp.seeds) * len(exp.grid_points()),
        "compute_s": compute_s,
        "wall_s": wall_s,
        "groups": groups,
        "runs": runs,
        "paper": paper_values(exp.name),
    }


def _base_name(base: str | None) -> str | None:
    """The base as the experiment file names it (relative to configs/), not this machine's path."""
    if base is None:
        return None
    parts = Path(base).parts
    return str(Path(*parts[parts.index("configs") + 1 :])) if "configs" in parts else Path(base).name


def eval_episodes_text(experiment: dict[str, Any]) -> str:
    """How many evaluation episodes on which split, as the experiment's overrides set them
    (`eval.episodes`, `eval.split`; the last one wins, as when the runs were built), e.g.
    "200 validation episodes"."""
    ev = {"episodes": str(EvalConfig.episodes), "split": EvalConfig.split}
    for o in experiment.get("overrides", []):
        key, _, value = str(o).partition("=")
        if key in ("eval.episodes", "eval.split"):
            ev[key.split(".")[1]] = value.strip()
    name = {"test": "test", "val": "validation", "drl_train": "DRL-train"}.get(ev["split"], ev["split"])
    return f"{ev['episodes']} {name} episodes"


def report_markdown(data: dict[str, Any]) -> str:
    methods = data["experiment_config"]["methods"]
    md = [
        f"# {data['experiment']}",
        "",
        data["description"],
        "",
        "Reproduce with:",
        "",
        f"    {data['command']}",
        f"    marl-uav report --sweep runs/{data['experiment']} --out docs/results",
        "",
    ]
    wall = "" if data["wall_s"] is None else f"; sweep wall time {data['wall_s'] / 60:.1f} min"
    md += [
        f"{data['runs_finished']} of {data['runs_planned']} runs finished; seeds {data['seeds']}; "
        f"{eval_episodes_text(data['experiment_config'])} per run; "
        f"compute {data['compute_s'] / 3600:.2f} h of one core (train + evaluation){wall}.",
        "",
    ]
    name = data["experiment"]
    if len(data["groups"]) > 1:
        md += [
            "## Accuracy (%) per grid point",
            "",
            *_pivot_md(
                data, methods, (*FLIGHT_ROWS, "bayes_foresight", "greedy_reference_path", "genie", "local_only")
            ),
            "",
        ]
        if "hdrl_moe" in methods and len(methods) > 1:
            md += [*_gaps_md(data, methods), ""]
        same = _identical_md(data, methods)
        md += [*same, ""] if same else []
    elif "hdrl_moe" in methods and len(methods) > 1:
        md += [*_gaps_md(data, methods), ""]
    if name.endswith(("fig3", "main", "noniid")):
        label = next((g["label"] for g in data["groups"] if g["label"] in ("d_max_m=800", "default")), None)
        if label:
            md += [*_success_md(data, label, methods), ""]
    if name.endswith("table5"):
        md += [*_convergence_md(data), ""]
    if data["paper"]:
        md += [
            "The paper's numbers for this experiment are the JSON's `paper` entry "
            "(`marl_uav/experiments/paper_values.py`); docs/results/section_v.md sets them beside ours.",
            "",
        ]
    md += ["## Tables per grid point", ""]
    for g in data["groups"]:
        md += [g["markdown"], ""]
    return "\n".join(md)


def write_report(
    sweep_dir: str | Path,
    out_dir: str | Path,
    *,
    command: str | None = None,
    wall_s: float | None = None,
    bounds: bool = True,
    experiment: str | Path | None = None,
) -> Path:
    """Write `<out_dir>/<experiment>.json` and `.md`; returns the JSON's path."""
    data = build_report(sweep_dir, command=command, wall_s=wall_s, bounds=bounds, experiment=experiment)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{data['experiment']}.json"  # compact: the notebook reads it, people read the .md
    write_json(path, data, compact=True)
    write_text_atomic(out / f"{data['experiment']}.md", report_markdown(data))
    return path


def refresh_flight_references(
    report_path: str | Path, experiment: str | Path | None = None, *, cache_path: str | Path | None = None
) -> Path:
    """Recompute the flight reference rows of a committed report (`<name>.json`, and its `.md`)
    without its sweep folder: each group's scenario is rebuilt from the experiment file (default
    `configs/experiments/<experiment>.yaml`, relative to the working folder) — its base, its
    overrides and the group's grid point, as `plan_runs` builds a run — and the old rows (the
    trajectory bound included) are replaced; nothing is retrained. `cache_path`: a JSON file
    shared between reports (scenarios repeat across them). Returns the JSON's path."""

    path = Path(report_path)
    data = read_json(path, "report of `marl-uav report`")
    if "groups" not in data or "experiment_config" not in data:
        raise ValueError(f"{path}: not a report of `marl-uav report` (no groups / experiment_config)")
    exp_path = (
        Path(experiment) if experiment is not None else Path("configs/experiments") / f"{data['experiment']}.yaml"
    )
    if not exp_path.is_file():
        raise FileNotFoundError(f"{exp_path}: the experiment file of {path.name} is missing (pass experiment=...)")
    exp = load_experiment(exp_path)[0]
    if exp.name != data["experiment"]:
        raise ValueError(f"{exp_path}: experiment {exp.name!r}, but {path.name} reports {data['experiment']!r}")
    cache_file = None if cache_path is None else Path(cache_path)
    cache: dict[str, Any] = json.loads(cache_file.read_text()) if cache_file and cache_file.is_file() else {}
    old = {"trajectory_bound", *FLIGHT_ROWS}
    for g in data["groups"]:
        grid = [f"{k}={_yaml_value(v)}" for k, v in g["grid"].items()]
        cfg = default_config(exp.base, [*exp.overrides, *grid])
        plain = to_dict(cfg)
        refs = _cached_rows(cache, plain["scenario"], plain["eval"], True)
        if cache_file is not None:
            write_json(cache_file, cache)
        g.pop("trajectory_bound", None)
        rows = [r for r in g["table"]["rows"] if r["name"] not in old]
        md = g["markdown"]
        lines = [ln for ln in md.rstrip("\n").split("\n") if not any(ln.startswith(f"| *{n}* |") for n in old)]
        g["flight_references"] = None if refs is None else {k: refs[k] for k in _GROUP_KEYS}
        if refs is not None:
            local, genie = (_acc(g["table"], n) for n in ("local_only", "genie"))
            table: ComparisonTable = _flight_table(
                refs, None if local is None else local["mean"], None if genie is None else genie["mean"]
            )
            new = table.to_dict()["rows"]
            for row in new:
                row["aggregate"] = {k: v for k, v in row["aggregate"].items() if k in AGGREGATE_KEYS}
            rows += new
            lines += [ln for ln in table.to_markdown().split("\n")[2:] if ln]
        g["table"]["rows"] = rows
        g["markdown"] = "\n".join(lines) + md[len(md.rstrip("\n")) :]
    write_json(path, data, compact=True)
    write_text_atomic(path.with_suffix(".md"), report_markdown(data))
    return path
