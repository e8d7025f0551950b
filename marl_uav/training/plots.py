"""Plots of a run: the training curve (from `log.csv`) and the flown paths against the reference
path (drawn by the env's `draw_scenario`). Plain matplotlib Figures on the Agg canvas (no
pyplot, no display); `*_figure` builds the figure, `plot_*` writes it.

The training curve shows what a reader needs first — accuracy in %, the UAV's path deviation,
the episode reward — then λ only when it moves (a fixed λ is a constant line) and the learning
diagnostics only when the log holds values that change (`diagnostics_every = 0` logs none).
One legend, below the panels, so it never covers a curve.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from marl_uav.envs.render import draw_scenario
from marl_uav.training.rundir import log_columns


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


@dataclass(frozen=True)
class Panel:
    key: str
    """The log.csv column."""
    title: str
    scale: float = 1.0
    """Multiplies the column (100: a share shown in %)."""
    partner: str | None = None
    """A column drawn dashed in the same colour (e.g. the Monte-Carlo return beside Q)."""
    always: bool = False
    """Shown whenever the column exists; otherwise only when it holds values that change."""
    raw: bool = False
    """Drawn as logged (a state such as λ), not as a rolling mean."""


PANELS = (
    Panel("accuracy", "accuracy (%)", scale=100.0, always=True),
    Panel("d_dev_m", "UAV path deviation d_dev (m)", always=True),
    Panel("reward", "episode reward", always=True),
    Panel("lambda", "λ (Lagrange multiplier of the d_max constraint)", raw=True),
    Panel("upload_ok_share", "upload success (%)", scale=100.0),
    Panel("critic_rank_corr", "critic: rank correlation over candidate selections"),
    Panel("gating_greedy_agreement", "router: agreement with greedy-entropy (%)", scale=100.0),
    Panel("q0_mean", "Q at slot 0 (solid) vs Monte-Carlo return (dashed)", partner="return0_mean"),
)
"""The training curve's panels, in order."""


def _changes(values: np.ndarray) -> bool:
    v = values[np.isfinite(values)]
    return len(v) >= 2 and float(np.ptp(v)) > 1e-12 * max(1.0, float(np.abs(v).max()))


def training_curve_figure(
    logs: dict[str, str | Path], *, title: str = "", window: int = 100, max_cols: int = 3
) -> Figure:
    """The training-curve figure of the runs `logs` (label → log.csv), overlaid (see the module
    docstring for which panels are drawn)."""
    data = {label: d for label, path in logs.items() if (d := log_columns(Path(path)))}
    shown = [
        p
        for p in PANELS
        if any(p.key in d for d in data.values())
        and (p.always or any(p.key in d and _changes(d[p.key]) for d in data.values()))
    ]
    cols = max(1, min(max_cols, len(shown)))
    rows = max(1, math.ceil(len(shown) / cols))
    fig = Figure(figsize=(4.6 * cols, 3.3 * rows + 0.9), dpi=110)
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel()
    for ax in axes[len(shown) :]:
        ax.set_visible(False)
    for label, d in data.items():
        for ax, p in zip(axes, shown):
            if p.key not in d or not np.isfinite(d[p.key]).any():  # this run logged none
                continue
            y = d[p.key] if p.raw else rolling(_fill(d[p.key]), window)
            (line,) = ax.plot(d["episode"], p.scale * y, label=label, lw=1.3)
            if p.partner is not None and p.partner in d and np.isfinite(d[p.partner]).any():
                other = rolling(_fill(d[p.partner]), window)
                ax.plot(d["episode"], p.scale * other, ls="--", lw=1.0, color=line.get_color())
    for ax, p in zip(axes, shown):
        ax.set_title(p.title, fontsize=10)
        ax.set_xlabel("episode")
        ax.grid(alpha=0.3)
        if p.raw:
            ax.ticklabel_format(axis="y", useOffset=False)
    if shown and data:
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 6), fontsize=9, frameon=False)
    if title:
        fig.suptitle(f"{title} (rolling mean over {window} episodes)", fontsize=11)
    fig.tight_layout(rect=(0.0, 0.9 / (3.3 * rows + 0.9), 1.0, 1.0))
    return fig


def plot_training_curve(
    log_path: str | Path,
    out_path: str | Path,
    *,
    title: str = "",
    logs: dict[str, str | Path] | None = None,
    window: int = 100,
) -> Path:
    """Write `training_curve_figure` of `log_path` (or of the runs `logs`: label → log.csv,
    e.g. the methods of `marl-uav run`) to `out_path` (PNG)."""
    fig = training_curve_figure(logs or {title or "run": log_path}, title=title, window=window)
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
