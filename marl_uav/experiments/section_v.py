"""The paper's §V figures and tables from the committed reports (`docs/results/<experiment>.json`,
written by `marl-uav report`); `analysis/section_v.ipynb` calls these. Each function takes the
loaded report(s) and returns a matplotlib Figure (or a markdown table), drawing only what the
reports hold: an unfinished grid point is simply absent.

    fig3(reports)      accuracy vs d_max per method, with the flight bound, the best found and the
                       best fixed flight (bayes_foresight), bayes_foresight and greedy on the
                       reference path (one panel per scenario; each method in its palette colour)
    table4(report)     successful-offload ratio per GD at d_max = 0.8 km, the paper's beside
    fig4(report)       non-IID: seed-0 test flights, offload share per GD, accuracy per method
    table5(reports)    accuracy vs K (U = K/2), HDRL-MoE vs HDRL (+ large K), the paper's beside
    fig5(report)       training reward (50-episode bins, mean ± std over seeds) at K = 8, 16
    table3(report)     HDRL-MoE's change per hyper-parameter setting, ours vs the paper's
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from marl_uav.envs.render import GD_COLOUR, REFERENCE_STYLE, Z_FLIGHT, Z_GD
from marl_uav.experiments.paper_values import TABLE_III, TABLE_IV, TABLE_V
from marl_uav.palette import REFERENCE_LINES, gd_label, method_colour, method_zorder
from marl_uav.training.config import METHODS

BOUND_STYLE: dict[str, tuple[str, str | tuple[int, tuple[int, ...]]]] = {  # row: (label, line style)
    "flight_bound": ("flight bound (any flight, upper bound)", (0, (1, 1))),
    "best_found_flight": ("best found flight (per episode, hindsight)", ":"),
    "best_fixed_flight_bayes": ("best fixed flight (chosen on val.)", (0, (5, 1, 1, 1))),
    "bayes_foresight": ("bayes_foresight (ref. path)", "-."),
    "greedy_reference_path": ("greedy on the reference path (no learning)", "-."),
    "genie": ("genie", "--"),
    "local_only": ("local only", "--"),
}


def load_reports(folder: str | Path) -> dict[str, dict[str, Any]]:
    """Every report JSON in `folder` (by experiment name) that `marl-uav report` wrote."""
    out = {}
    for p in sorted(Path(folder).glob("*.json")):
        data = json.loads(p.read_text())
        if isinstance(data, dict) and "groups" in data and "paper" in data and "runs" in data:
            out[data["experiment"]] = data
    return out


def _legend_below(fig: Figure, ax: Any, height_in: float) -> None:
    """One legend for the figure, below its panels (never over a curve or a bar)."""
    handles, labels = ax.get_legend_handles_labels()
    rows = math.ceil(len(labels) / 4)
    if handles:
        fig.legend(handles, labels, loc="lower center", ncol=min(4, len(labels)), fontsize=7, frameon=False)
    fig.tight_layout(rect=(0.0, min(0.5, (0.17 * rows + 0.05) / height_in), 1.0, 1.0))


def _row(group: dict[str, Any], name: str) -> dict[str, Any] | None:
    return next((r for r in group["table"]["rows"] if r["name"] == name), None)


def _acc(group: dict[str, Any], name: str) -> tuple[float, float] | None:
    r = _row(group, name)
    if r is None or r["cells"]["accuracy"]["mean"] is None:
        return None
    c = r["cells"]["accuracy"]
    return 100 * c["mean"], 100 * c["std"]


def _methods(report: dict[str, Any]) -> list[str]:
    have = report["experiment_config"]["methods"]
    return [m for m in METHODS if m in have]


def fig3(reports: list[dict[str, Any]]) -> Any:
    """Accuracy vs d_max, one panel per report (a Fig. 3 sweep each)."""
    fig = Figure(figsize=(6.5 * len(reports), 5.2))
    axes = fig.subplots(1, len(reports), squeeze=False)
    for ax, rep in zip(axes[0], reports):
        groups = sorted(rep["groups"], key=lambda g: g["grid"]["scenario.reward.d_max_m"])
        xs = [g["grid"]["scenario.reward.d_max_m"] / 1000 for g in groups]
        for m in _methods(rep):
            pts = [(x, *a) for x, g in zip(xs, groups) if (a := _acc(g, m)) is not None]
            if pts:
                x, mu, sd = zip(*pts)
                ax.errorbar(
                    x, mu, yerr=sd, marker="o", capsize=3, label=m, color=method_colour(m), zorder=method_zorder(m)
                )
        for name, (label, style) in BOUND_STYLE.items():
            line = [(x, a[0]) for x, g in zip(xs, groups) if (a := _acc(g, name)) is not None]
            if line and name not in ("genie", "local_only"):
                bx, by = zip(*line)
                colour = REFERENCE_LINES.get(name, {}).get("color", "grey")
                ax.plot(bx, by, linestyle=style, color=colour, label=label)
        ax.set_xlabel("d_max (km)")
        ax.set_ylabel("accuracy (%)")
        ax.set_title(f"{rep['experiment']} (3 seeds, mean ± std)")
        ax.grid(alpha=0.3)
    _legend_below(fig, axes[0][0], 5.2)
    return fig


def _group(report: dict[str, Any], label_prefix: str) -> dict[str, Any] | None:
    return next((g for g in report["groups"] if g["label"].startswith(label_prefix)), None)


def table4(report: dict[str, Any], label: str = "d_max_m=800") -> str:
    """Markdown: successful-offload ratio (%) per GD at `label`, the paper's in brackets (K = 4)."""
    g = _group(report, label) or (report["groups"][0] if len(report["groups"]) == 1 else None)
    if g is None:
        return f"{report['experiment']}: no {label} group yet"
    k = max(len(r["metrics"]["offload_success_ratio_per_gd"]) for r in report["runs"])
    lines = ["| method | " + " | ".join(gd_label(i) for i in range(k)) + " | mean |", "|---|" + "---:|" * (k + 1)]
    for m in _methods(report):
        row = _row(g, m)
        if row is None:
            continue
        per = row["aggregate"]["offload_success_ratio_per_gd"]
        paper = TABLE_IV["rows"].get(m) if k == 4 else None
        cells = []
        for i, c in enumerate(per):
            v = "—" if not c or c["mean"] is None else f"{100 * c['mean']:.2f}"
            cells.append(v + (f" ({paper[i]:.2f})" if paper else ""))
        mean = row["aggregate"]["offload_success_ratio_mean"]["mean"]
        cells.append(("—" if mean is None else f"{100 * mean:.2f}") + (f" ({paper[4]:.2f})" if paper else ""))
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def fig4(report: dict[str, Any]) -> Any:
    """Non-IID: the seed-0 test flights per method, and the offload share per GD with accuracy."""
    methods = [m for m in _methods(report) if any(r["method"] == m and "flights" in r for r in report["runs"])]
    fig = Figure(figsize=(12, 5.6))
    a, b = fig.subplots(1, 2)
    ref = gd = None
    for m in methods:
        r = next(r for r in report["runs"] if r["method"] == m and "flights" in r)
        f = np.asarray(r["flights"][0])
        a.plot(f[:, 0], f[:, 1], zorder=Z_FLIGHT, label=m, color=method_colour(m))
        ref, gd = np.asarray(r["reference"]), np.asarray(r["gd_xy"])
    if ref is not None and gd is not None:
        a.plot(ref[:, 0], ref[:, 1], **REFERENCE_STYLE, label="reference path")
        a.scatter(gd[:, 0], gd[:, 1], s=60, marker="s", color=GD_COLOUR, edgecolors="k", zorder=Z_GD, label="GDs")
        for i, (x, y) in enumerate(gd):
            a.annotate(gd_label(i), (x, y), textcoords="offset points", xytext=(4, 4), fontsize=8, zorder=Z_GD)
    a.set_aspect("equal")
    a.set_title("(a) first test flight, seed 0")
    a.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3, frameon=False)
    g = report["groups"][0]
    width = 0.8 / max(1, len(methods))
    for j, m in enumerate(methods):
        row = _row(g, m)
        if row is None:
            continue
        share = [100 * (c["mean"] or 0.0) for c in row["aggregate"]["offload_share_per_gd"]]
        x = np.arange(len(share)) + j * width
        acc = _acc(g, m)
        b.bar(x, share, width, label=f"{m} ({acc[0]:.2f} %)" if acc else m, color=method_colour(m))
    b.set_xticks(np.arange(len(share)) + 0.4 - width / 2, [gd_label(i) for i in range(len(share))])
    b.set_ylabel("offloaded share of periods (%)")
    b.set_title("(b) offload share per GD (legend: accuracy)")
    b.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=3, frameon=False)
    fig.suptitle(report["experiment"])
    fig.tight_layout()
    return fig


def _k_points(reports: list[dict[str, Any]], method: str) -> list[tuple[int, float, float]]:
    pts = []
    for rep in reports:
        for g in rep["groups"]:
            k = g["grid"].get("scenario.gds.count")
            a = _acc(g, method)
            if k is not None and a is not None:
                pts.append((int(k), *a))
    return sorted(pts)


def table5(reports: list[dict[str, Any]]) -> str:
    """Markdown: accuracy (%) per K for HDRL-MoE and HDRL, the gain, the paper's beside."""
    ks = sorted({p[0] for m in ("hdrl_moe", "hdrl") for p in _k_points(reports, m)})
    if not ks:
        return "no Table V group yet"
    lines = ["| method | " + " | ".join(f"K = {k}" for k in ks) + " |", "|---|" + "---:|" * len(ks)]
    acc = {m: {p[0]: p[1:] for p in _k_points(reports, m)} for m in ("hdrl_moe", "hdrl")}
    for m in ("hdrl_moe", "hdrl"):
        cells = []
        for k in ks:
            v = acc[m].get(k)
            paper = TABLE_V[m].get(k)
            cells.append(("—" if v is None else f"{v[0]:.2f} ± {v[1]:.2f}") + (f" ({paper:.2f})" if paper else ""))
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    gains = []
    for k in ks:
        a, b = acc["hdrl_moe"].get(k), acc["hdrl"].get(k)
        paper = TABLE_V["gain"].get(k)
        gains.append(("—" if a is None or b is None else f"{a[0] - b[0]:+.2f}") + (f" ({paper:+.2f})" if paper else ""))
    lines.append("| gain | " + " | ".join(gains) + " |")
    return "\n".join(lines)


def fig5(report: dict[str, Any], ks: tuple[int, ...] = (2, 4, 8, 16)) -> Any:
    """Training reward (50-episode bins; mean ± std over seeds) per K, HDRL-MoE vs HDRL."""
    fig = Figure(figsize=(4 * len(ks), 4.0))
    axes = fig.subplots(1, len(ks), squeeze=False)
    for ax, k in zip(axes[0], ks):
        for m in ("hdrl_moe", "hdrl"):
            curves = [
                r["curve"]["reward"]
                for r in report["runs"]
                if r["method"] == m and r["grid"].get("scenario.gds.count") == k and "curve" in r
            ]
            if not curves:
                continue
            n = min(map(len, curves))
            c = np.asarray([cv[:n] for cv in curves])
            x = (np.arange(n) + 0.5) * report["runs"][0]["curve"]["bin"]
            mu, sd = c.mean(axis=0), c.std(axis=0)
            ax.plot(x, mu, label=f"{m} ({len(curves)} seeds)", color=method_colour(m))
            ax.fill_between(x, mu - sd, mu + sd, alpha=0.25, color=method_colour(m))
            eps = [
                r["convergence_episode"]
                for r in report["runs"]
                if r["method"] == m
                and r["grid"].get("scenario.gds.count") == k
                and r.get("convergence_episode") is not None
            ]
            if eps:
                ax.axvline(float(np.mean(eps)), ls=":", color=ax.lines[-1].get_color())
        ax.set_title(f"K = {k}")
        ax.set_xlabel("episode")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("training reward")
    fig.suptitle(f"{report['experiment']}: convergence (dotted: 95 % episode)")
    _legend_below(fig, axes[0][0], 4.0)
    return fig


def table3(report: dict[str, Any]) -> str:
    """Markdown: HDRL-MoE accuracy per hyper-parameter setting and its change from the default,
    the paper's beside."""
    base = _group(report, "default")
    if base is None:
        return "no Table III default group yet"
    b = _acc(base, "hdrl_moe")
    assert b is not None
    lines = [
        f"default: {b[0]:.2f} ± {b[1]:.2f} (paper {TABLE_III['default']:.2f})",
        "",
        "| setting | accuracy (%) | change | paper | paper's change |",
        "|---|---:|---:|---:|---:|",
    ]
    for g in report["groups"]:
        if g["label"] == "default":
            continue
        ((key, value),) = g["grid"].items()
        a = _acc(g, "hdrl_moe")
        paper = TABLE_III["rows"].get(key, {}).get(value)
        cells = "— | —" if a is None else f"{a[0]:.2f} ± {a[1]:.2f} | {a[0] - b[0]:+.2f}"
        pc = "— | —" if paper is None else f"{paper:.2f} | {paper - TABLE_III['default']:+.2f}"
        lines.append(f"| {key.split('.')[-1]} = {value:g} | {cells} | {pc} |")
    return "\n".join(lines)
