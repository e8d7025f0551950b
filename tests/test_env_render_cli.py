"""Rendering (rgb frames, headless human mode, the reusable trajectory figure), the scenario
report, and smoke tests of `marl-uav scenario` and `marl-uav bench --quick`."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import marl_uav
from marl_uav.cli import main
from marl_uav.config import load_scenario

OV = ["data.table=synthetic", "data.synthetic_samples=200", "gds.count=3", "offload.max_offload=2"]


def test_rgb_array_frame() -> None:
    env = marl_uav.raw_env(overrides=OV, render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    for _ in range(10):
        a = env.agent_selection
        env.step(env.action_space(a).sample())
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.shape[:2] == first.shape[:2]
    assert not np.array_equal(first, frame)  # the trajectory grew
    env.close()


def test_human_mode_headless_does_not_crash(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SDL_VIDEODRIVER", "offscreen-does-not-exist")
    env = marl_uav.raw_env(overrides=OV, render_mode="human")
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert env.render() is None
        assert env.render() is None
    env.close()


def test_render_without_mode_returns_none() -> None:
    env = marl_uav.raw_env(overrides=OV)
    env.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert env.render() is None


def test_draw_scenario_for_paper_figures() -> None:
    from matplotlib.figure import Figure

    from marl_uav.envs.render import draw_scenario, figure_to_rgb

    env = marl_uav.raw_env(overrides=OV)
    env.reset(seed=0)
    fig = Figure(figsize=(4, 4), dpi=50)
    ax = fig.add_subplot(1, 1, 1)
    t1 = env.reference_xy + 20.0
    draw_scenario(
        ax,
        env.gd_xy,
        env.reference_xy,
        [t1, t1 * 0.5],
        trajectory_labels=["a", "b"],
        area=(-500, 500, 0, 1000),
        entropy=np.array([0.1, 0.5, 0.9]),
        offloading=np.array([1, 0, 1]),
        uav_xy=t1[5],
    )
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert {"reference path", "a", "b", "GDs", "offloading", "UAV"} <= set(labels)
    assert figure_to_rgb(fig).shape == (200, 200, 3)


def test_scenario_report_construction() -> None:
    from marl_uav.sim.feasibility import period_capacity
    from marl_uav.sim.geometry import path_deviation
    from marl_uav.tools.scenario_report import fly_toward, geometry_world, max_deviation, serve_reports

    world = geometry_world(load_scenario(None, OV))
    reps = serve_reports(world)
    assert [r.gd for r in reps] == [0, 1, 2]
    need = world.ratios_W[-1] * world.cfg.offload.payload_bits
    n = world.num_slots
    follow = np.vstack([world.ref_xy_N2[1:], world.ref_xy_N2[-1:]])
    for r in reps:
        assert r.rms_m is not None and r.leave_slot is not None and r.detour_slots is not None
        # re-fly the reported detour: it serves the GD and has the reported deviation
        slots = np.arange(n)
        on = (slots >= r.leave_slot) & (slots < r.leave_slot + r.detour_slots)
        targets = np.where(on[:, None], world.gd_xy_K2[r.gd], follow)[None]
        traj = fly_toward(world, targets)
        assert (period_capacity(world, traj)[0, :, r.gd] >= need).any()
        assert path_deviation(traj, world.ref_xy_N2)[0] == pytest.approx(r.rms_m)
    straight, bound = max_deviation(world)
    assert max(r.rms_m for r in reps if r.rms_m is not None) <= straight <= bound


def test_cli_scenario(tmp_path, capsys) -> None:
    out = tmp_path / "pic" / "s.png"
    assert main(["scenario", "--set", "gds.count=3", "--set", "offload.max_offload=2", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert out.is_file() and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "GD 0:" in text and "GD 2:" in text and "GD 3:" not in text  # GD 0 … GD K−1, as expert_k
    assert "feasibility along the reference path" in text and "ω=0.55" in text
    assert "d_max = 0.4 km" in text and "d_max = 1.0 km" in text
    assert not list(tmp_path.glob("pic/.*"))  # no temp file left behind


def test_cli_scenario_default_picture_goes_under_runs(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)  # a checkout's root: the default must not drop a file there
    assert main(["scenario", "--set", "gds.count=3", "--set", "offload.max_offload=2"]) == 0
    assert (tmp_path / "runs" / "scenario.png").is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["runs"]


def test_cli_scenario_bad_override(capsys) -> None:
    assert main(["scenario", "--set", "offload.max_offload=9"]) == 2
    assert "offload.max_offload" in capsys.readouterr().err


def test_cli_bench_quick(tmp_path, capsys) -> None:
    path = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--section", "env", "--json", str(path)]) == 0
    text = capsys.readouterr().out
    assert "tictactoe_v3_turns_per_s" in text and "ratio aec / tictactoe" in text
    rows = json.loads(path.read_text())["rows"]
    names = {r["name"] for r in rows}
    assert {"batched_core_slots_per_s (B=1)", "batched_core_slots_per_s (B=1024)"} <= names
    assert "parallel_slots_per_s (K=4)" in names
    assert all(r["value"] > 0 for r in rows)


def test_bench_sections_table(monkeypatch) -> None:
    from marl_uav.timing import BenchOptions, Row
    from marl_uav.tools import bench

    assert {"env", "train", "train_full", "train_population"} <= set(bench.SECTIONS)
    monkeypatch.setitem(bench.SECTIONS, "dummy", lambda opt: [Row("dummy", "x", 1.0, "u")])
    rows = bench.run(BenchOptions(quick=True), ["dummy"])
    assert rows == [Row("dummy", "x", 1.0, "u")]
    with pytest.raises(ValueError, match="unknown section"):
        bench.run(BenchOptions(quick=True), ["nope"])


def test_bench_page_is_rendered_from_its_json(tmp_path, monkeypatch) -> None:
    """`--json` + `--markdown`: the dated page with the machine, the load and the command, each
    row once; --markdown alone is refused."""
    from marl_uav.timing import Row
    from marl_uav.tools import bench

    monkeypatch.setitem(bench.SECTIONS, "dummy", lambda opt: [Row("dummy", "x per s", 2.5, "u", (2.0, 2.5, 3.0))])
    js, md = tmp_path / "results" / "bench.json", tmp_path / "results" / "perf.md"
    assert main(["bench", "--section", "dummy", "--json", str(js), "--markdown", str(md), "--note", "quiet"]) == 0
    payload = json.loads(js.read_text())
    assert payload["machine"]["cpu_capability"] and payload["machine"]["cores"] >= 1
    assert payload["note"] == "quiet" and payload["command"].startswith("marl-uav bench --section dummy --json")
    assert "--note" not in payload["command"]
    assert payload["rows"] == [
        {"section": "dummy", "name": "x per s", "value": 2.5, "unit": "u", "runs": [2.0, 2.5, 3.0]}
    ]
    page = md.read_text()
    assert payload["generated_utc"] in page and payload["machine"]["cpu_model"] in page
    assert "| x per s | 2.5 | u | 2, 2.5, 3 |" in page and "(bench.json)" in page and "conditions: quiet" in page
    with pytest.raises(SystemExit, match="--markdown renders the rows --json writes"):
        main(["bench", "--section", "dummy", "--markdown", str(md)])


def test_bench_accuracy_recipe_is_the_shipped_file() -> None:
    """`train_ours` times configs/train/structured_accuracy.yaml: its overrides give the same
    run config as the file (so the bench cannot drift from the recipe it reports)."""
    from pathlib import Path

    from marl_uav.tools.bench import ACCURACY
    from marl_uav.training.config import load_run_config

    recipe = load_run_config(Path(__file__).resolve().parents[1] / "configs/train/structured_accuracy.yaml")
    assert load_run_config(None, list(ACCURACY)) == recipe
    assert load_run_config(None, list(ACCURACY[:-1])) != recipe


def test_bench_steady_state_flies_the_plan() -> None:
    """With a planned heading the steady-state bench's snapshot flies the planner's leader (as
    after the exploration), and its timed loop runs."""
    from marl_uav.timing import BenchOptions
    from marl_uav.tools.bench import ACCURACY, QUICK_PLANS, _cfg, _episodes_per_s
    from marl_uav.training.trainer import _Run

    over = [*ACCURACY, *QUICK_PLANS, "train.batch_episodes=4", "train.episodes=100"]
    cfg = _cfg(BenchOptions(quick=True), over)
    run = _Run(cfg)
    assert run.learner.policy.plan is not None
    assert run.actors.frozen().heading_part is run.learner.policy.plan.part()
    rate, runs, collect_ms, update_ms = _episodes_per_s(cfg, 0.05, 1)
    assert rate > 0 and len(runs) == 1 and collect_ms > 0 and update_ms > 0


def test_a_closed_pipe_is_not_an_error() -> None:
    """`marl-uav config | head -1`: the reader stops early; the command says nothing and exits 0.
    The pipe is shrunk to 4 KiB so the rest of the output cannot fit in it."""
    import fcntl
    import os
    import subprocess
    import sys

    r, w = os.pipe()
    fcntl.fcntl(w, fcntl.F_SETPIPE_SZ, 4096)
    proc = subprocess.Popen([sys.executable, "-m", "marl_uav.cli", "config"], stdout=w, stderr=subprocess.PIPE)
    os.close(w)
    with os.fdopen(r, "rb") as out:
        assert out.read(100)  # the first lines, then the reader goes away, as `head -1` does
    assert proc.stderr is not None
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 0 and "error" not in err, err
