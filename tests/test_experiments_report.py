"""`marl-uav report`: a sweep folder as docs/results/<experiment>.{json,md}."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from marl_uav.cli import main
from marl_uav.experiments.config import GridAxis
from marl_uav.experiments.report import CACHE, convergence_episode, write_report
from marl_uav.experiments.runner import run_sweep

from .test_experiments import _exp, fake_load, fake_train


def test_convergence_episode_finds_the_95_percent_point() -> None:
    r = np.concatenate([np.zeros(200), np.linspace(0.0, 1.0, 1000), np.ones(800)])
    e = convergence_episode(r)
    # The 100-episode mean reaches 0.95 when its window ends 50 episodes past the ramp's 0.95 point.
    assert e is not None and abs(e - (200 + 950 + 49)) <= 1
    assert convergence_episode(r[::-1]) is None  # a falling curve never converges upward
    assert convergence_episode(r[:400]) is None  # too short for the first window and the final 500
    step = np.concatenate([np.zeros(1000), np.ones(1000)])
    assert convergence_episode(step) == 1000 + 95 - 1


def test_report_adds_the_trajectory_bound_and_the_paper(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    exp = _exp(name="paper_fig3", seeds=(0, 1), grid=(GridAxis(key="scenario.reward.d_max_m", values=(800.0, 60.0)),),
               methods=("hdrl_moe", "gi"))  # fmt: skip
    sweep = tmp_path / "sweep"
    run_sweep(exp, sweep, train_fn=fake_train, load_fn=fake_load, progress=False)
    path = write_report(sweep, tmp_path / "docs")
    data = json.loads(path.read_text())
    assert data["runs_finished"] == data["runs_planned"] == 8
    assert [g["label"] for g in data["groups"]] == ["d_max_m=800.0", "d_max_m=60.0"]
    tb = [g["trajectory_bound"]["accuracy"] for g in data["groups"]]
    rows = [{r["name"] for r in g["table"]["rows"]} for g in data["groups"]]
    assert all({"trajectory_bound", "bayes_foresight", "genie", "hdrl_moe", "gi"} <= names for names in rows)
    assert tb[0] >= tb[1] - 0.02  # a looser d_max does not search a worse flight (same episodes)
    assert data["paper"]["table4"]["rows"]["gi"][-1] == 95.62
    seed0 = [r for r in data["runs"] if r["seed"] == 0]
    assert seed0 and all(len(r["flights"]) == 3 for r in seed0)
    assert all("flights" not in r for r in data["runs"] if r["seed"] == 1)
    md = (tmp_path / "docs" / "paper_fig3.md").read_text()
    assert "HDRL-MoE minus each method" in md and "| − gi |" in md and "trajectory_bound" in md
    # The bound is cached: a second report reads it back instead of searching again.
    cache = json.loads((sweep / CACHE).read_text())
    assert len(cache) == 2
    (sweep / CACHE).write_text(json.dumps({k: dict(v, accuracy=0.5) for k, v in cache.items()}))
    again = json.loads(write_report(sweep, tmp_path / "docs2").read_text())
    assert [g["trajectory_bound"]["accuracy"] for g in again["groups"]] == [0.5, 0.5]
    assert main(["report", "--sweep", str(tmp_path / "nothing"), "--out", str(tmp_path / "x")]) == 2
    assert "not a sweep folder" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
