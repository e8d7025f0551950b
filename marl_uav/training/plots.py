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
    """Reward, accuracy, d_dev and λ against the episode (rolling mean over `window`), then the
    learning diagnostics where the log has them: the critic's ranking of candidate selections,
    the gating's agreement with greedy-entropy and its logit spread, Q at the first slot against
    the Monte-Carlo return, the TD error, and the served distance against the reference path's.
    `logs` (label → log.csv) overlays several runs (e.g. the methods of `marl-uav run`)."""
    series = logs or {title or "run": log_path}
    fig, axes = _figure(3, 4, (16, 9.5))
    panels = (
        ("reward", "episode reward"),
        ("accuracy", "accuracy"),
        ("d_dev_m", "d_dev (m)"),
        ("lambda", "λ"),
        ("critic_rank_corr", "critic: rank corr. over candidate subsets"),
        ("gating_greedy_agreement", "gating: agreement with greedy-entropy"),
        ("gating_logit_spread", "gating: logit spread"),
        ("offload_share_max", "largest per-GD offload share"),
        ("q0_mean", "Q at slot 0 (solid) vs MC return (dashed)"),
        ("td_error", "mean |TD error|"),
        ("served_dist_m", "served distance (solid) vs reference's (dashed), m"),
        ("upload_ok_share", "upload success share"),
    )
    partner = {"q0_mean": "return0_mean", "served_dist_m": "served_dist_ref_m"}
    for label, path in series.items():
        data = read_log(path)
        if not data:
            continue
        for ax, (key, name) in zip(axes.ravel(), panels):
            if key not in data:
                ax.set_visible(False)
                continue
            # λ is a state, not a noisy per-episode sample: plot it raw (a rolling mean of a
            # constant shows float noise as structure).
            y = data[key] if key == "lambda" else rolling(_fill(data[key]), window)
            (line,) = ax.plot(data["episode"], y, label=label, lw=1.2)
            if key in partner and partner[key] in data:
                ax.plot(
                    data["episode"], rolling(_fill(data[partner[key]]), window), ls="--", lw=1.0, color=line.get_color()
                )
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
