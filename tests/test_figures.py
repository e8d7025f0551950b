"""The figures a user reads first, checked through their matplotlib objects: the reference path
above the flights, GDs in a colour no method has and numbered GD 0 … GD K−1 everywhere (as the agents expert_k), a
training curve of a few readable panels with one legend clear of the data, §V legends outside
the panels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure

from marl_uav.envs.render import GD_COLOUR
from marl_uav.experiments import section_v
from marl_uav.palette import gd_label, method_colour
from marl_uav.runs.plots import (
    PANELS,
    plot_training_curve,
    plot_trajectories,
    reference_accuracies,
    training_curve_figure,
    trajectories_figure,
)
from marl_uav.sim import World

from .conftest import small_scenario


def _panels(fig: Figure) -> list:
    """The data panels (the caption's axes are drawn without axis lines)."""
    return [ax for ax in fig.axes if ax.axison]


def _caption(fig: Figure):
    (cap,) = [ax for ax in fig.axes if not ax.axison]
    return cap


def _legend(fig: Figure):
    assert not fig.legends and all(ax.get_legend() is None for ax in _panels(fig))
    legend = _caption(fig).get_legend()
    assert legend is not None
    return legend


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
    assert names == [f"GD {k}" for k in range(world.num_gds)] == sorted(gd_label(k) for k in range(4))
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
    shown = _panels(fig)
    titles = [ax.get_title() for ax in shown]
    # λ fixed at 0, upload success constant, diagnostics not logged: only the three outcomes.
    assert titles == ["accuracy (%)", "UAV path deviation d_dev (m)", "episode reward"]
    acc = shown[0].get_lines()[0].get_ydata()
    assert 60 < float(np.min(acc)) and float(np.max(acc)) < 100  # in %, as the tables
    legend = _legend(fig)
    assert [t.get_text() for t in legend.get_texts()] == ["hdrl_moe"]
    assert all(_below(fig, legend, ax) for ax in shown)  # a row of its own under full rows
    out = plot_training_curve(log, tmp_path / "curve.png", title="hdrl_moe")
    assert out.read_bytes()[:4] == b"\x89PNG"


def test_training_curve_shows_lambda_and_diagnostics_when_they_move(tmp_path: Path) -> None:
    a = _log(tmp_path / "a.csv", 60, lam=None, diagnostics=True)
    b = _log(tmp_path / "b.csv", 60)
    fig = training_curve_figure({"lagrangian": a, "fixed": b}, window=5)
    titles = [ax.get_title() for ax in _panels(fig)]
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
    assert [t.get_text() for t in _legend(fig).get_texts()] == ["lagrangian", "fixed"]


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
def test_gd_numbering_is_the_agents_everywhere(k: int) -> None:
    """GD k is `expert_k`: the env's agents and the maps' and tables' labels agree."""
    import marl_uav

    env = marl_uav.env(
        overrides=["scenario.data.table=synthetic", f"scenario.gds.count={k}", "scenario.offload.max_offload=2"]
    )
    experts = [a for a in env.possible_agents if a.startswith("expert_")]
    assert [gd_label(i) for i in range(k)] == [f"GD {a.removeprefix('expert_')}" for a in experts]
    report = {
        "experiment": "x",
        "experiment_config": {"methods": ["gi"]},
        "runs": [{"metrics": {"offload_success_ratio_per_gd": [1.0] * k}}],
        "groups": [{"label": "d_max_m=800", "table": {"rows": []}}],
    }
    assert section_v.table4(report).startswith("| method | " + " | ".join(f"GD {i}" for i in range(k)) + " |")


def _run_dir(root: Path, method: str, *, router: str = "learned", gamma: float = 1.0, episodes: int = 120) -> Path:
    """A run directory as `marl-uav train` leaves it: log.csv (diagnostics measured every 50
    episodes, repeated between) and the config.yaml lines the caption reads."""
    d = root / method
    d.mkdir()
    _log(d / "log.csv", episodes, diagnostics=True)
    # the log repeats a diagnostic until the next measurement: three measurements (0, 50, 100)
    lines = (d / "log.csv").read_text().splitlines()
    head = lines[0].split(",")
    rows = [r.split(",") for r in lines[1:]]
    for col in ("critic_rank_corr", "gating_greedy_agreement"):
        j = head.index(col)
        for i, r in enumerate(rows):
            r[j] = rows[i - i % 50][j] if i % 50 else r[j]
            if router != "learned" and col == "gating_greedy_agreement":
                r[j] = "nan"
    (d / "log.csv").write_text("\n".join([lines[0], *(",".join(r) for r in rows)]) + "\n")
    (d / "config.yaml").write_text(
        f"train:\n  team:\n    router: {router}\n  gamma: {gamma}\n  update_path: ours\n  tau_critic: 0.001\n"
    )
    return d / "log.csv"


def _run_logs(tmp_path: Path) -> dict[str, Path]:
    return {
        m: _run_dir(tmp_path, m, router="greedy_entropy" if m == "gi" else "learned") for m in ("hdrl_moe", "ft", "gi")
    }


def _colours(ax, labels) -> dict[str, tuple]:
    return {ln.get_label(): to_rgba(ln.get_color()) for ln in ax.get_lines() if ln.get_label() in labels}


def test_one_colour_per_method_across_a_runs_figures(tmp_path: Path) -> None:
    """HDRL-MoE, FT and GI keep their colour in the overlaid curve, a method's own curve, the map of
    flown paths and a sweep's figures — whatever order or company they are drawn in."""
    logs = _run_logs(tmp_path)
    methods = list(logs)
    want = {m: to_rgba(method_colour(m)) for m in methods}
    assert len(set(want.values())) == 3
    overlaid = training_curve_figure(logs)
    for ax in _panels(overlaid):
        got = _colours(ax, methods)
        assert got and all(got[m] == want[m] for m in got), ax.get_title()
    alone = training_curve_figure({"ft": logs["ft"]})
    assert _colours(_panels(alone)[0], ["ft"]) == {"ft": want["ft"]}  # not the cycle's first colour
    world = World.build(small_scenario())
    ref = world.ref_xy_N2
    flights = trajectories_figure(world, [ref + 10.0, ref - 10.0, ref], ["gi", "hdrl_moe", "ft"])
    assert _colours(flights.axes[0], methods) == want
    fig3 = section_v.fig3([_report()])
    bars = {c.get_label(): to_rgba(c.lines[0].get_color()) for c in fig3.axes[0].containers}
    assert {m: bars[m] for m in ("hdrl_moe", "gi")} == {m: want[m] for m in ("hdrl_moe", "gi")}
    assert method_colour("my_team") == method_colour("my_team") != method_colour("hdrl_moe")


def test_training_curve_has_no_empty_panel_and_explains_each(tmp_path: Path) -> None:
    """Every axes of the figure holds data or the legend and caption; the caption explains every
    panel shown, the return's baseline and why Q sits below its return; GI (router greedy-entropy)
    is left out of the router-agreement panel, and the caption says why."""
    fig = training_curve_figure(_run_logs(tmp_path), window=10)
    panels = _panels(fig)
    assert all(ax.get_lines() for ax in panels)
    assert all(ax.get_visible() for ax in fig.axes)  # no hidden (blank) cell in the grid
    cap = _caption(fig)
    text = " ".join(t.get_text() for t in cap.texts)
    for p in PANELS:
        if p.title in [ax.get_title() for ax in panels]:
            assert p.caption.split(":")[0] in text.replace("\n", " "), p.key
    flat = text.replace("\n", " ")
    assert "gain over local-only" in flat and "not converged" in flat and "γ = 1" in flat
    assert "not drawn for gi" in flat
    router = next(ax for ax in panels if ax.get_title().startswith("router"))
    assert sorted(ln.get_label() for ln in router.get_lines()) == ["ft", "hdrl_moe"]
    legend_box = cap.get_legend()
    assert legend_box is not None and not any(_overlap(fig, legend_box, ax) for ax in panels)


def test_discounted_critic_is_said_so(tmp_path: Path) -> None:
    fig = training_curve_figure({"hdrl_moe": _run_dir(tmp_path, "hdrl_moe", gamma=0.95)})
    flat = " ".join(t.get_text() for t in _caption(fig).texts).replace("\n", " ")
    assert "γ = 0.95" in flat and "discounted" in flat and "not converged" not in flat


def test_short_series_are_points_and_references_are_drawn(tmp_path: Path) -> None:
    logs = _run_logs(tmp_path)
    fig = training_curve_figure(logs, references={"greedy_reference_path": 0.8741, "local_only": 0.792})
    panels = {ax.get_title(): ax for ax in _panels(fig)}
    critic = panels["critic: rank correlation over candidate selections"]
    for line in critic.get_lines():  # measured at episodes 0, 50, 100: three points, each marked
        assert list(line.get_xdata()) == [0, 50, 100] and line.get_marker() == "o"
    acc = _lines_by_label(panels["accuracy (%)"])
    greedy, local = acc["greedy on the reference path (test)"], acc["local-only (test)"]
    assert list(greedy.get_ydata()) == [pytest.approx(87.41)] * 2 and local.get_linestyle() == ":"
    assert all(line.get_marker() in (None, "None", "") for line in panels["accuracy (%)"].get_lines())


def test_reference_lines_come_from_the_run_metrics(tmp_path: Path) -> None:
    logs = _run_logs(tmp_path)
    (tmp_path / "metrics.json").write_text(
        '{"bounds": {"greedy_reference_path": {"accuracy": 0.87}, "local_only": {"accuracy": 0.79}, '
        '"genie": {"accuracy": 0.93}, "ceiling": {"accuracy": 0.9}}}'
    )
    assert reference_accuracies(tmp_path) == {"greedy_reference_path": 0.87, "local_only": 0.79, "genie": 0.93}
    out = plot_training_curve(tmp_path / "unused", tmp_path / "curve.png", logs=dict(logs))
    assert out.is_file()


def _overlap(fig: Figure, a, b) -> bool:
    FigureCanvasAgg(fig).draw()
    r = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    x, y = a.get_window_extent(r), b.get_window_extent(r)
    return x.x0 < y.x1 and y.x0 < x.x1 and x.y0 < y.y1 and y.y0 < x.y1


def test_gd_labels_stay_off_the_flown_paths() -> None:
    world = World.build(small_scenario())
    ref = world.ref_xy_N2
    # a flight through every GD's label corner of old (up and right of the GD)
    near = np.vstack([ref, world.gd_xy_K2 + 15.0])
    fig = trajectories_figure(world, [near], ["hdrl_moe"])
    ax = fig.axes[0]
    FigureCanvasAgg(fig).draw()
    r = fig.canvas.get_renderer()  # type: ignore[attr-defined]
    pts = ax.transData.transform(np.vstack([ref, near]))
    for t in ax.texts:
        box = t.get_window_extent(r)
        inside = (pts[:, 0] > box.x0) & (pts[:, 0] < box.x1) & (pts[:, 1] > box.y0) & (pts[:, 1] < box.y1)
        assert not inside.any(), t.get_text()


def test_sweep_figures_draw_greedy_on_the_reference_path(tmp_path: Path) -> None:
    """§V's Fig. 3 and a sweep's accuracy plot draw the no-learning reference beside the methods."""
    from marl_uav.runs.plots import accuracy_vs_axis

    rep = _report()
    for g in rep["groups"]:
        g["table"]["rows"].append(
            {"name": "greedy_reference_path", "kind": "bound", "cells": {"accuracy": {"mean": 0.874, "std": 0.0}}}
        )
    ax = section_v.fig3([rep]).axes[0]
    greedy = _lines_by_label(ax)["greedy on the reference path (no learning)"]
    assert to_rgba(greedy.get_color()) == to_rgba("black") and list(greedy.get_ydata()) == [87.4, 87.4]
    for g in rep["groups"]:
        for r in g["table"]["rows"]:
            r.setdefault("kind", "method")
    rep["grid_keys"] = ["scenario.reward.d_max_m"]
    assert accuracy_vs_axis(rep, tmp_path).is_file()  # the reference row is no method: no KeyError, no marker
