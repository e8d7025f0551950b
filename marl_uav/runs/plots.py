"""The figures of finished runs and sweeps (the one plots module; nothing of the training loop
draws: `marl-uav train` / `run` / `sweep` and `marl-uav plot` call these).

* A run: the training curve (from `log.csv`) and the flown paths against the reference path
  (drawn by the env's `draw_scenario`). Plain matplotlib Figures on the Agg canvas (no pyplot,
  no display); `*_figure` builds the figure, `plot_*` writes it; `draw_run_curve` is the one
  call a command makes after training.
* A sweep's `results.json`: accuracy vs a grid axis (Fig. 3) and per-GD offloading success bars
  (Table IV), `plot` / `plot_results` (matplotlib with the Agg backend).

The training curve shows what a reader needs first — accuracy in %, with the reference rows of
the run's `metrics.json` (greedy on the reference path, local-only, genie) as horizontal lines,
the UAV's path deviation, the episode reward — then λ only when it moves (a fixed λ is a
constant line) and the learning diagnostics only when the log holds values that change
(`diagnostics_every = 0` logs none): a sampled diagnostic at the episodes it was measured, a
short series as points, the router's agreement with greedy-entropy only for a learned router.
Each method has its `marl_uav.palette` colour in every figure. The legend and a caption that
explains every panel (and why the Monte-Carlo return is not the episode reward, and why Q sits
below it) fill the last row's free cells, so no cell of the grid is empty and nothing covers a
curve.
"""

from __future__ import annotations

import json
import math
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from marl_uav.envs.render import draw_scenario
from marl_uav.hdrl.config import nest_train
from marl_uav.palette import REFERENCE_LINES, gd_label, method_colour, method_zorder
from marl_uav.schema import ConfigError, read_json, read_yaml
from marl_uav.training.rundir import CONFIG, LOG, METRICS, TRAINING_CURVE, log_columns, read_metrics


def rolling(x: np.ndarray, window: int) -> np.ndarray:
    if len(x) == 0:
        return x
    w = max(1, min(window, len(x)))
    c = np.cumsum(np.insert(x, 0, 0.0))
    head = c[1:w] / np.arange(1, w)
    return np.concatenate([head, (c[w:] - c[:-w]) / w])


def _fill(x: np.ndarray) -> np.ndarray:
    """NaN (no value yet, or no attempt that episode) → the previous value (0 before any)."""
    out = np.array(x, dtype=float)
    last = 0.0
    for i, v in enumerate(out):
        if np.isfinite(v):
            last = v
        else:
            out[i] = last
    return out


SHORT_SERIES = 12
"""A series of at most this many points is drawn with a marker at each point."""


@dataclass(frozen=True)
class Panel:
    key: str
    """The log.csv column."""
    title: str
    caption: str
    """What the panel shows, for the figure's caption."""
    scale: float = 1.0
    """Multiplies the column (100: a share shown in %)."""
    partner: str | None = None
    """A column drawn dashed in the same colour (e.g. the Monte-Carlo return beside Q)."""
    always: bool = False
    """Shown whenever the column exists; otherwise only when it holds values that change."""
    raw: bool = False
    """Drawn as logged (a state such as λ), not as a rolling mean."""
    sampled: bool = False
    """Measured every `train.diagnostics_every` episodes, the last value repeated on the rows
    between: drawn at the episodes it was measured (where it changes), as points."""
    learned_router: bool = False
    """Means something only for a learned router (`train.team.router: learned`)."""


PANELS = (
    Panel(
        "accuracy",
        "accuracy (%)",
        "accuracy: of the training episodes (exploration noise on).",
        scale=100.0,
        always=True,
    ),
    Panel(
        "d_dev_m",
        "UAV path deviation d_dev (m)",
        "d_dev: RMS distance of the flight from the reference path.",
        always=True,
    ),
    Panel(
        "reward",
        "episode reward",
        "episode reward: the env's, Σ_n r_inf − λ·dev (r_inf = −CE of the answers: negative).",
        always=True,
    ),
    Panel("lambda", "λ (Lagrange multiplier of the d_max constraint)", "λ: as logged.", raw=True),
    Panel(
        "upload_ok_share",
        "upload success (%)",
        "upload success: share of the uploads that fit through the uplink.",
        scale=100.0,
    ),
    Panel(
        "critic_rank_corr",
        "critic: rank correlation over candidate selections",
        "critic rank correlation: Pearson correlation of Q over the candidate U-subsets with their "
        "realised gains on fixed states (0: cannot tell selections apart, 1: ranks them as the data).",
        sampled=True,
    ),
    Panel(
        "gating_greedy_agreement",
        "router: agreement with greedy-entropy (%)",
        "router agreement: share of the learned router's top-U picks that greedy-entropy also picks, on fixed states.",
        scale=100.0,
        sampled=True,
        learned_router=True,
    ),
    Panel(
        "q0_mean",
        "Q at slot 0 (solid) vs Monte-Carlo return (dashed)",
        "Q at slot 0 (summed over the critics) and the Monte-Carlo return it estimates: the "
        "critic's reward summed over the replay batch's episodes.",
        partner="return0_mean",
    ),
)
"""The training curve's panels, in order."""


@dataclass(frozen=True)
class RunInfo:
    """What a training curve's caption needs from a run's `config.yaml` (None: no config)."""

    router: str | None = None
    gamma: float | None = None
    update_path: str | None = None
    tau_critic: float | None = None

    @classmethod
    def beside(cls, log: Path) -> RunInfo:
        path = log.parent / CONFIG
        if not path.is_file():
            return cls()
        train = nest_train(read_yaml(path), str(path)).get("train") or {}  # flat or in parts

        def part(name: str) -> dict[str, Any]:
            section = train.get(name)
            return section if isinstance(section, dict) else {}

        return cls(
            router=part("team").get("router", "learned"),
            gamma=float(part("optim").get("gamma", 1.0)),
            update_path=str(part("update").get("update_path", "ours")),
            tau_critic=float(part("optim").get("tau_critic", 1e-3)),
        )


def _changes(values: np.ndarray) -> bool:
    v = values[np.isfinite(values)]
    return len(v) >= 2 and float(np.ptp(v)) > 1e-12 * max(1.0, float(np.abs(v).max()))


def measured(episodes: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (episode, value) points of a sampled column: its first finite value and every change
    (the log repeats a measurement until the next)."""
    ok = np.isfinite(values)
    v, e = values[ok], episodes[ok]
    keep = np.concatenate([[True], v[1:] != v[:-1]]) if len(v) else np.zeros(0, bool)
    return e[keep], v[keep]


def _q_gap_note(infos: dict[str, RunInfo]) -> str:
    """Why the Monte-Carlo return is not the episode reward, and why Q sits below it, from the
    runs' configs (see `marl_uav.hdrl.paths`: `our_rewards`, `UpdateStats.q0_mean`)."""
    paths = {i.update_path for i in infos.values() if i.update_path is not None}
    gammas = {i.gamma for i in infos.values() if i.gamma is not None}
    taus = sorted({i.tau_critic for i in infos.values() if i.tau_critic is not None})
    notes = []
    if "ours" in paths:
        notes.append(
            "On the default update path the critic's reward subtracts the local answers' CE (a "
            "baseline no decision changes): its return is the gain over local-only, positive, "
            "while the episode reward is negative."
        )
    if "paper" in paths:
        notes.append("On the paper's path the critic's reward is the episode reward.")
    if gammas == {1.0}:
        tau = ", ".join(f"{t:g}" for t in taus) or "train.tau_critic"
        notes.append(
            "γ = 1: neither is discounted, and both use the same reward, so a Q below its return is "
            f"a critic that has not converged yet (its targets bootstrap through a target critic "
            f"soft-updated at τ_c = {tau})."
        )
    elif gammas:
        notes.append(
            f"γ = {', '.join(f'{g:g}' for g in sorted(gammas))}: Q estimates the discounted return, "
            "below the undiscounted one drawn, besides any gap of a critic still converging."
        )
    return " ".join(notes)


def _readable_y(ax: Any) -> None:
    """Plain tick labels (no offset), and a visible span around a constant line (FT's d_dev)."""
    ax.ticklabel_format(axis="y", useOffset=False)
    ys = [np.asarray(ln.get_ydata(), dtype=float) for ln in ax.get_lines()]
    ys = [y[np.isfinite(y)] for y in ys if np.isfinite(y).any()]
    if ys:
        lo, hi = min(float(y.min()) for y in ys), max(float(y.max()) for y in ys)
        if hi - lo < 1e-6 * max(1.0, abs(hi)):
            pad = max(1.0, 0.05 * abs(hi))
            ax.set_ylim(lo - pad, hi + pad)


def _caption_axes(fig: Figure, gs: Any, shown: int, cols: int, rows: int) -> Any:
    """The axes the legend and caption go in: the last row's free cells, or a row of their own."""
    free = rows * cols - shown
    if free > 0:
        ax = fig.add_subplot(gs[rows - 1, cols - free :])
    else:
        ax = fig.add_subplot(gs[rows, :])
    ax.set_axis_off()
    return ax


def training_curve_figure(
    logs: dict[str, str | Path],
    *,
    title: str = "",
    window: int = 100,
    max_cols: int = 3,
    references: dict[str, float] | None = None,
) -> Figure:
    """The training-curve figure of the runs `logs` (label → log.csv), overlaid, each method in
    its `method_colour`; `references` (row name → accuracy in [0, 1], e.g. from
    `reference_accuracies`) are drawn as horizontal lines on the accuracy panel (see the module
    docstring for which panels are drawn). The legend and a caption explaining every panel sit
    in the free cells of the last row (or a row below the panels)."""
    data = {label: d for label, path in logs.items() if (d := log_columns(Path(path)))}
    infos = {label: RunInfo.beside(Path(logs[label])) for label in data}

    def drawn(p: Panel, label: str) -> bool:
        d = data[label]
        if p.key not in d or not np.isfinite(d[p.key]).any():  # this run logged none
            return False
        return not (p.learned_router and infos[label].router not in (None, "learned"))

    shown = [
        p
        for p in PANELS
        if any(drawn(p, lbl) for lbl in data)
        and (p.always or any(drawn(p, lbl) and _changes(data[lbl][p.key]) for lbl in data))
    ]
    n = max(1, len(shown))
    cols = max(1, min(max_cols, n))
    rows = math.ceil(n / cols)
    extra = 1 if rows * cols == n else 0
    fig = Figure(figsize=(4.6 * cols, 3.3 * (rows + extra) + 0.4), dpi=110)
    gs = fig.add_gridspec(rows + extra, cols)
    axes = [fig.add_subplot(gs[i // cols, i % cols]) for i in range(len(shown))]
    for label, d in data.items():
        style: dict[str, Any] = {"color": method_colour(label), "zorder": method_zorder(label), "lw": 1.3}
        for ax, p in zip(axes, shown):
            if not drawn(p, label):
                continue
            if p.sampled:
                x, y = measured(d["episode"], d[p.key])
            else:  # from the first logged value (Q and its return exist only once updates start)
                first = int(np.argmax(np.isfinite(d[p.key])))
                x, y = d["episode"][first:], d[p.key][first:]
                y = y if p.raw else rolling(_fill(y), window)
            marker = "o" if len(x) <= SHORT_SERIES else None
            ax.plot(x, p.scale * y, label=label, marker=marker, ms=4, **style)
            if p.partner is not None and p.partner in d and np.isfinite(d[p.partner]).any():
                first = int(np.argmax(np.isfinite(d[p.partner])))
                other = rolling(_fill(d[p.partner][first:]), window)
                x = d["episode"][first:]
                ax.plot(x, p.scale * other, ls="--", marker=marker, ms=3, **{**style, "lw": 1.0})
    refs = {n: a for n, a in (references or {}).items() if n in REFERENCE_LINES}
    if not (shown and shown[0].key == "accuracy"):
        refs = {}
    for name, acc in refs.items():
        ref = REFERENCE_LINES[name]
        axes[0].axhline(100 * acc, lw=1.0, ls=ref["ls"], color=ref["color"], label=f"{ref['label']} (test)")
    for ax, p in zip(axes, shown):
        ax.set_title(p.title, fontsize=10)
        ax.set_xlabel("episode")
        ax.grid(alpha=0.3)
        _readable_y(ax)
    cap = _caption_axes(fig, gs, len(shown), cols, rows)
    if axes and data:
        handles, labels = axes[0].get_legend_handles_labels()
        cap.legend(handles, labels, loc="upper center", ncol=min(len(labels), 3), fontsize=9, frameon=False)
    lines = [p.caption for p in shown]
    if refs:
        lines.insert(1, "Horizontal lines: reference rows on the test episodes (no learning), from metrics.json.")
    skipped = [lbl for lbl in data if infos[lbl].router not in (None, "learned")]
    if any(p.learned_router for p in PANELS) and skipped:
        lines.append(
            f"Router agreement not drawn for {', '.join(skipped)}: its router is not the learned one "
            "(greedy-entropy agrees with itself 100 % by definition)."
        )
    if any(p.sampled for p in shown):
        lines.append("Points: the diagnostics, measured every train.diagnostics_every episodes.")
    if any(p.key == "q0_mean" for p in shown):
        lines.append(_q_gap_note(infos))
    lines.append(f"Lines other than the diagnostics' and λ: rolling means over {window} episodes.")
    free_cols = cols if rows * cols == len(shown) else rows * cols - len(shown)
    width = int(80 * free_cols)
    text = "\n".join(textwrap.fill(line, width) for line in lines if line)
    cap.text(0.0, 0.72 if axes else 1.0, text, va="top", ha="left", fontsize=7.5, transform=cap.transAxes)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return fig


def reference_accuracies(run_dir: str | Path) -> dict[str, float]:
    """The reference rows' test accuracies a run directory's `metrics.json` holds (a `marl-uav
    run` directory's `bounds`, or a trained run's after `marl-uav evaluate`); {} when none."""
    data = read_metrics(Path(run_dir)).data
    bounds = data.get("bounds") or (data.get("evaluation") or {}).get("bounds") or {}
    out = {}
    for name, row in bounds.items():
        m = row.get("metrics", row) if isinstance(row, dict) else {}
        if name in REFERENCE_LINES and isinstance(m.get("accuracy"), (int, float)):
            out[name] = float(m["accuracy"])
    return out


def plot_training_curve(
    log_path: str | Path,
    out_path: str | Path,
    *,
    title: str = "",
    logs: dict[str, str | Path] | None = None,
    window: int = 100,
    references: dict[str, float] | None = None,
) -> Path:
    """Write `training_curve_figure` of `log_path` (or of the runs `logs`: label → log.csv,
    e.g. the methods of `marl-uav run`) to `out_path` (PNG); `references` default to those of
    the `metrics.json` beside `log_path` (`reference_accuracies`)."""
    if references is None:
        references = reference_accuracies(Path(log_path).parent)
    fig = training_curve_figure(logs or {title or "run": log_path}, title=title, window=window, references=references)
    out = Path(out_path)
    fig.savefig(out)
    return out


def trajectories_figure(
    world: Any, trajectories: Sequence[np.ndarray], labels: Sequence[str], *, title: str = ""
) -> Figure:
    """The flown paths (each (N, 2), metres) over the GDs and the reference path (drawn above
    the flights, `draw_scenario`)."""
    cfg = world.cfg
    fig = Figure(figsize=(6.5, 6.5), dpi=110)
    ax = fig.add_subplot(1, 1, 1)
    draw_scenario(
        ax,
        world.gd_xy_K2,
        world.ref_xy_N2,
        list(trajectories),
        area=(cfg.area.x_min, cfg.area.x_max, cfg.area.y_min, cfg.area.y_max),
        trajectory_labels=list(labels),
        title=title or None,
    )
    fig.tight_layout()
    return fig


def plot_trajectories(
    world: Any, trajectories: Sequence[np.ndarray], labels: Sequence[str], out_path: str | Path, *, title: str = ""
) -> Path:
    """Write `trajectories_figure` to `out_path` (PNG)."""
    out = Path(out_path)
    trajectories_figure(world, trajectories, labels, title=title).savefig(out)
    return out


def draw_run_curve(run_dir: Path, title: str) -> None:
    """A finished run's `training_curve.png` (what `marl-uav train`, `run` and `sweep` draw after
    training); a failure is a warning, never a lost run."""
    try:
        plot_training_curve(run_dir / LOG, run_dir / TRAINING_CURVE, title=title)
    except Exception as exc:  # a plot must never lose a finished run
        print(f"warning: training curve not plotted: {exc}")


# -- a sweep's figures ----------------------------------------------------------------------------
def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def load_results(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if path.is_dir():
        path = path / "results.json"
    if path.name == METRICS or (path.parent / LOG).is_file():
        raise ConfigError(
            f"{path}: this is a training run's file, not a sweep's results.json; "
            f"plot the run directory instead: marl-uav plot {path.parent}"
        )
    if not path.is_file():
        raise ConfigError(f"{path}: no sweep results file (run `marl-uav sweep` first)")
    data = read_json(path, "sweep results file")
    if "groups" not in data:
        raise ConfigError(f"{path}: not a sweep results file (no 'groups')")
    return data


def _rows(group: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {r["name"]: r for r in group["table"]["rows"]}


def accuracy_vs_axis(data: dict[str, Any], out: Path, axis: str | None = None) -> Path | None:
    """Accuracy (mean ± std over seeds) of each method against grid axis `axis` (default: the
    first), in its `method_colour`; the reference rows of `REFERENCE_LINES` (greedy on the
    reference path, local-only, genie) as grey or black lines. None if the sweep has no grid."""
    keys = data.get("grid_keys") or []
    if not keys:
        return None
    axis = axis or keys[0]
    if axis not in keys:
        raise ConfigError(f"--axis: {axis!r} is not a grid key of this sweep ({keys})")
    plt = _pyplot()
    xs = [g["grid"][axis] for g in data["groups"]]
    series: dict[str, list[tuple[float, float | None, float | None]]] = {}
    for x, g in zip(xs, data["groups"]):
        for name, row in _rows(g).items():
            if name.startswith("genie_policy_path:") or (row["kind"] == "bound" and name not in REFERENCE_LINES):
                continue
            c = row["cells"]["accuracy"]
            series.setdefault(name, []).append((float(x), c["mean"], c["std"]))
    fig, ax = plt.subplots(figsize=(7.5, 4))
    for name, pts in series.items():
        pts = [p for p in pts if p[1] is not None]
        if not pts:
            continue
        x, m, s = zip(*pts)
        label = name
        if name in REFERENCE_LINES:
            ref = REFERENCE_LINES[name]
            style = {"linestyle": ref["ls"], "color": ref["color"], "marker": None}
            label = f"{ref['label']} (no learning)"
        else:
            style = {"marker": "o", "color": method_colour(name), "zorder": method_zorder(name)}
        ax.errorbar(x, [100 * v for v in m], yerr=[100 * (v or 0.0) for v in s], label=label, capsize=3, **style)
    short = axis.rsplit(".", 1)[-1]
    ax.set_xlabel(short + (" (m)" if short.endswith("_m") else ""))
    ax.set_ylabel("classification accuracy (%)")
    ax.set_title(f"{data['experiment']}: accuracy vs {short}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    path = out / f"accuracy_vs_{short}.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def success_per_gd(data: dict[str, Any], out: Path, group: str | None = None) -> Path:
    """Bars of the per-GD successful-offloading ratio (mean over seeds) for each method, at grid
    point `group` (a label such as `d_max_m=800`; default: the one with d_max 800 if present,
    else the first)."""
    groups = {g["label"]: g for g in data["groups"]}
    if group is None:
        group = next((lbl for lbl in groups if "d_max_m=800" in lbl), next(iter(groups)))
    if group not in groups:
        raise ConfigError(f"--group: {group!r} is not a grid point of this sweep ({list(groups)})")
    plt = _pyplot()
    methods = [(n, r) for n, r in _rows(groups[group]).items() if r["kind"] == "method"]
    k = max((len(r["aggregate"].get("offload_success_ratio_per_gd", [])) for _, r in methods), default=0)
    fig, ax = plt.subplots(figsize=(max(7.5, 1.2 * k + 4.5), 4))
    width = 0.8 / max(len(methods), 1)
    for i, (name, row) in enumerate(methods):
        per = row["aggregate"].get("offload_success_ratio_per_gd", [])
        # A GD that never attempted has no ratio: no bar (NaN), not a misleading 0.
        means = [100 * c["mean"] if c["mean"] is not None else float("nan") for c in per]
        stds = [100 * (c["std"] or 0.0) for c in per]
        lo = [min(s, m) if m == m else 0.0 for s, m in zip(stds, means)]  # keep the bars inside [0, 100]
        hi = [min(s, 100 - m) if m == m else 0.0 for s, m in zip(stds, means)]
        ax.bar(
            [j + i * width for j in range(len(per))],
            means,
            width,
            yerr=[lo, hi],
            capsize=2,
            label=name,
            color=method_colour(name),
        )
    ax.set_xticks([j + 0.4 - width / 2 for j in range(k)], [gd_label(j) for j in range(k)])
    ax.set_ylabel("successful offloading ratio (%)")
    ax.set_title(f"{data['experiment']} ({group}): per-GD offloading success (no bar: never attempted)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    path = out / f"success_per_gd_{group.replace('=', '').replace(',', '_')}.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def run_logs(path: Path) -> dict[str, Path]:
    """The training logs a directory holds: a run's own `log.csv`, or (a `marl-uav run`
    directory) each method subdirectory's, by method name; empty for anything else."""
    if (path / LOG).is_file():
        return {path.name: path / LOG}
    return {d.name: d / LOG for d in sorted(path.iterdir()) if (d / LOG).is_file()} if path.is_dir() else {}


def plot(
    target: str | Path, out_dir: str | Path | None = None, *, axis: str | None = None, group: str | None = None
) -> list[Path]:
    """`marl-uav plot TARGET`: a training run or `marl-uav run` directory → its training curve(s)
    (`training_curve.png`, the methods overlaid); a sweep directory or results.json → every
    sweep figure (`plot_results`). PNGs go to `out_dir` (default: beside TARGET's files)."""
    path = Path(target)
    logs = run_logs(path)
    if not logs:
        return plot_results(path, out_dir, axis=axis, group=group)
    out = Path(out_dir) if out_dir is not None else path
    out.mkdir(parents=True, exist_ok=True)
    first = next(iter(logs.values()))
    return [plot_training_curve(first, out / TRAINING_CURVE, title=path.name, logs=dict(logs))]


def plot_results(
    results: str | Path, out_dir: str | Path | None = None, *, axis: str | None = None, group: str | None = None
) -> list[Path]:
    """Every figure of a sweep; PNGs go to `out_dir` (default: the results file's folder)."""
    data = load_results(results)
    res_path = Path(results)
    out = Path(out_dir) if out_dir is not None else (res_path if res_path.is_dir() else res_path.parent)
    out.mkdir(parents=True, exist_ok=True)
    paths = [p for p in (accuracy_vs_axis(data, out, axis),) if p is not None]
    paths.append(success_per_gd(data, out, group))
    return paths
