"""The figures a user reads first, checked through their matplotlib objects: the reference path
above the flights, GDs in a colour no method has and numbered GD 1 … GD K everywhere, a
training curve of a few readable panels with one legend clear of the data, §V legends outside
the panels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure

from marl_uav.envs.render import GD_COLOUR, gd_label
from marl_uav.experiments import section_v
from marl_uav.sim import World
from marl_uav.training.plots import plot_training_curve, plot_trajectories, training_curve_figure, trajectories_figure

from .conftest import small_scenario


def _lines_by_label(ax) -> dict[str, object]:
    return {line.get_label(): line for line in ax.get_lines()}


def _below(fig: Figure, artist, ax) -> bool:
    """`artist` is drawn entirely below `ax`'s plotting area (window coordinates)."""
    FigureCanvasAgg(fig).draw()
    r = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    return artist.get_window_extent(r).y1 <= ax.get_window_extent(r).y0 + 1e-6


def test_trajectories_map(tmp_path: Path) -> None:
    world = World.build(small_scenario())
    ref = world.ref_xy_N2
    flights = [ref + 30.0, ref - 30.0, ref * 0.9]
    labels = ["hdrl_moe", "ft", "gi"]
    fig = trajectories_figure(world, flights, labels, title="t")
    ax = fig.axes[0]
    lines = _lines_by_label(ax)
    reference = lines["reference path"]
    for m in labels:
        assert reference.get_zorder() > lines[m].get_zorder(), m  # drawn above every flight
    assert to_rgba(reference.get_color()) == to_rgba("k") and reference.get_linestyle() == "--"
    gds = next(c for c in ax.collections if c.get_label() == "GDs")
    gd_rgba = tuple(gds.get_facecolor()[0])
    assert gd_rgba == to_rgba(GD_COLOUR)
    assert all(to_rgba(lines[m].get_color()) != gd_rgba for m in labels)
    assert gds.get_zorder() > reference.get_zorder()
    names = sorted(t.get_text() for t in ax.texts)
    assert names == [f"GD {k}" for k in range(1, world.num_gds + 1)] == sorted(gd_label(k) for k in range(4))
    assert _below(fig, ax.get_legend(), ax)  # the legend covers no flight
    out = plot_trajectories(world, flights, labels, tmp_path / "trajectories.png")
    assert out.read_bytes()[:4] == b"\x89PNG"


def _log(path: Path, episodes: int, *, lam: float | None = 0.0, diagnostics: bool = False) -> Path:
    rng = np.random.default_rng(0)
    cols = ["episode", "reward", "accuracy", "d_dev_m", "upload_ok_share", "lambda", "critic_rank_corr", "q0_mean"]
    cols += ["return0_mean", "gating_greedy_agreement"]
    rows = []
    for e in range(episodes):
        lam_e = lam if lam is not None else 0.01 * e
        diag = [rng.uniform(0, 1), 1 + e, 2 + e, rng.uniform(0, 1)] if diagnostics else [np.nan] * 4
        rows.append([e, rng.normal(), 0.7 + 0.001 * e, 20 + rng.normal(), 1.0, lam_e, *diag])
    path.write_text(",".join(cols) + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return path


def test_training_curve_a_few_readable_panels(tmp_path: Path) -> None:
    log = _log(tmp_path / "log.csv", 120)
    fig = training_curve_figure({"hdrl_moe": log}, title="hdrl_moe", window=10)
    shown = [ax for ax in fig.axes if ax.get_visible()]
    titles = [ax.get_title() for ax in shown]
    # λ fixed at 0, upload success constant, diagnostics not logged: only the three outcomes.
    assert titles == ["accuracy (%)", "UAV path deviation d_dev (m)", "episode reward"]
    acc = shown[0].get_lines()[0].get_ydata()
    assert 60 < float(np.min(acc)) and float(np.max(acc)) < 100  # in %, as the tables
    assert all(ax.get_legend() is None for ax in fig.axes) and len(fig.legends) == 1
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["hdrl_moe"]
    assert all(_below(fig, fig.legends[0], ax) for ax in shown)
    out = plot_training_curve(log, tmp_path / "curve.png", title="hdrl_moe")
    assert out.read_bytes()[:4] == b"\x89PNG"


def test_training_curve_shows_lambda_and_diagnostics_when_they_move(tmp_path: Path) -> None:
    a = _log(tmp_path / "a.csv", 60, lam=None, diagnostics=True)
    b = _log(tmp_path / "b.csv", 60)
    fig = training_curve_figure({"lagrangian": a, "fixed": b}, window=5)
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert titles[:4] == [
        "accuracy (%)",
        "UAV path deviation d_dev (m)",
        "episode reward",
        "λ (Lagrange multiplier of the d_max constraint)",
    ]
    assert "critic: rank correlation over candidate selections" in titles
    assert "Q at slot 0 (solid) vs Monte-Carlo return (dashed)" in titles
    assert "upload success (%)" not in titles  # constant 1.0 in both logs
    q = next(ax for ax in fig.axes if ax.get_title().startswith("Q at slot 0"))
    assert [ln.get_linestyle() for ln in q.get_lines()] == ["-", "--"]  # Q and its MC return (one run logs them)
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["lagrangian", "fixed"]


def _report() -> dict:
    def row(name: str, acc: float) -> dict:
        return {"name": name, "cells": {"accuracy": {"mean": acc, "std": 0.01}}}

    groups = [
        {
            "grid": {"scenario.reward.d_max_m": d},
            "label": f"d_max_m={d}",
            "table": {"rows": [row("hdrl_moe", 0.8), row("gi", 0.78), row("flight_bound", 0.9)]},
        }
        for d in (400, 800)
    ]
    return {"experiment": "x", "experiment_config": {"methods": ["gi", "hdrl_moe"]}, "groups": groups}


def test_section_v_legend_outside_the_data() -> None:
    fig = section_v.fig3([_report(), _report()])
    assert all(ax.get_legend() is None for ax in fig.axes) and len(fig.legends) == 1
    texts = [t.get_text() for t in fig.legends[0].get_texts()]
    assert [t for t in texts if t in ("hdrl_moe", "gi")] == ["hdrl_moe", "gi"]  # the one method order
    assert all(_below(fig, fig.legends[0], ax) for ax in fig.axes)


@pytest.mark.parametrize("k", [3, 5])
def test_gd_numbering_is_one_based_everywhere(k: int) -> None:
    assert [gd_label(i) for i in range(k)] == [f"GD {i}" for i in range(1, k + 1)]
