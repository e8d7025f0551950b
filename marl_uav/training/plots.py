"""Plots of a run: the training curve (from `log.csv`) and trajectories against the reference
path (drawn by the env's `draw_scenario`). matplotlib with the Agg backend; no work at import."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np


def _figure(nrows: int, ncols: int, size: tuple[float, float]) -> tuple[Any, Any]:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt.subplots(nrows, ncols, figsize=size, squeeze=False)


def rolling(x: np.ndarray, window: int) -> np.ndarray:
    if len(x) == 0:
        return x
    w = max(1, min(window, len(x)))
    c = np.cumsum(np.insert(x, 0, 0.0))
    head = c[1:w] / np.arange(1, w)
    return np.concatenate([head, (c[w:] - c[:-w]) / w])


def read_log(path: str | Path) -> dict[str, np.ndarray]:
    with Path(path).open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return {}
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def plot_training_curve(
    log_path: str | Path,
    out_path: str | Path,
    *,
    title: str = "",
    logs: dict[str, str | Path] | None = None,
    window: int = 100,
) -> Path:
    """Reward, accuracy, d_dev and λ against the episode (rolling mean over `window`). `logs`
    (label → log.csv) overlays several runs (e.g. the methods of `marl-uav run`)."""
    series = logs or {title or "run": log_path}
    fig, axes = _figure(2, 2, (10, 6.5))
    panels = (("reward", "episode reward"), ("accuracy", "accuracy"), ("d_dev_m", "d_dev (m)"), ("lambda", "λ"))
    for label, path in series.items():
        data = read_log(path)
        if not data:
            continue
        for ax, (key, name) in zip(axes.ravel(), panels):
            # λ is a state, not a noisy per-episode sample: plot it raw (a rolling mean of a
            # constant shows float noise as structure).
            y = data[key] if key == "lambda" else rolling(data[key], window)
            ax.plot(data["episode"], y, label=label, lw=1.2)
            if key == "lambda":
                ax.ticklabel_format(axis="y", useOffset=False)
            ax.set_title(name)
            ax.set_xlabel("episode")
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out_path)
    fig.savefig(out, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return out


def plot_trajectories(
    world: Any, trajectories: Sequence[np.ndarray], labels: Sequence[str], out_path: str | Path, *, title: str = ""
) -> Path:
    """Trajectories (each (N, 2), metres) over the GDs and the reference path."""
    from marl_uav.envs.render import draw_scenario

    cfg = world.cfg
    fig, axes = _figure(1, 1, (6.5, 6.5))
    ax = axes[0, 0]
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
    out = Path(out_path)
    fig.savefig(out, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return out
