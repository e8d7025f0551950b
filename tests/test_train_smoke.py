"""Tiny-budget smoke tests: every method trains, writes a complete run directory and loads back as
a deterministic team; the Lagrangian mode moves λ; the `train`, `evaluate` and `run` commands
work end to end; bad configs fail at load time naming the field; the shipped run config loads."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from marl_uav.cli import main
from marl_uav.evaluation import evaluate_team, evaluation_world
from marl_uav.hdrl.config import ExploreConfig, TrainConfig
from marl_uav.runs.evaluate import load_policy
from marl_uav.schema import ConfigError
from marl_uav.training.config import PRESETS, load_run_config
from marl_uav.training.trainer import train

from .conftest import TINY_TRAIN as TINY

REPO = Path(__file__).resolve().parents[1]
RUN_FILES = {"config.yaml", "log.csv", "checkpoint.pt", "policy.pt", "metrics.json"}


def test_the_train_command_draws_the_curve_the_training_loop_does_not(tmp_path: Path) -> None:
    """Figures are drawn by the commands people run (`marl_uav.runs.plots`), not by the loop."""
    loop = train(load_run_config(None, TINY), tmp_path / "api", progress=False)
    assert not (loop / "training_curve.png").exists()
    assert (
        main(["train", "--out", str(tmp_path / "cli"), "--no-progress", *(a for o in TINY for a in ("--set", o))]) == 0
    )
    assert (tmp_path / "cli" / "training_curve.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("method", PRESETS)
def test_every_method_trains_and_loads(tmp_path: Path, method: str) -> None:
    cfg = load_run_config(None, TINY).with_method(method)
    assert cfg.method == method
    out = train(cfg, tmp_path / method, progress=False)
    assert RUN_FILES <= {p.name for p in out.iterdir()}
    with (out / "log.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["episode"]) for r in rows] == list(range(6))
    assert all(np.isfinite(float(r["critic_loss"])) for r in rows[2:])
    loaded, team = load_policy(out)
    assert loaded == cfg
    world = evaluation_world(loaded.scenario, loaded.eval)
    a = evaluate_team(world, team, episodes=4, seed=1).metrics
    b = evaluate_team(world, team, episodes=4, seed=1).metrics
    assert a == b  # deterministic use
    assert 0.0 <= a["accuracy"] <= 1.0
    assert loaded.scenario.observation.observe_entropy == (method != "hdrl_ue")


def test_lagrangian_mode_adapts_lambda(tmp_path: Path) -> None:
    # d_max far below any flight's deviation: λ must rise from its start.
    cfg = load_run_config(
        None, [*TINY, "train.constraint=lagrangian", "scenario.reward.d_max_m=50", "train.lagrange_lr=0.01"]
    )
    out = train(cfg, tmp_path / "lag", progress=False)
    with (out / "log.csv").open() as fh:
        lams = [float(r["lambda"]) for r in csv.DictReader(fh)]
    assert lams[0] == cfg.scenario.reward.deviation_weight
    assert lams[-1] > lams[0]
    assert all(b > a for a, b in zip(lams, lams[1:]))
    assert lams[-1] < cfg.train.objective.lagrange_max
    training = json.loads((out / "metrics.json").read_text())["training"]
    assert training["final_lambda"] > lams[-1]
    # the hash is reproducible per CPU kind: the run records which kind it ran on
    assert training["machine"]["cpu_capability"] == torch.backends.cpu.get_cpu_capability()


def test_annealing_and_floor() -> None:
    t = TrainConfig().explore
    assert t.temperatures(0) == (0.5, 0.5, 0.1)
    tx, to, var = t.temperatures(5000)
    assert tx == to == t.temperature_floor and var == pytest.approx(0.1 * 0.995**5000)
    paper = ExploreConfig(temperature_floor=0.0)
    assert paper.temperatures(5000)[0] == pytest.approx(0.5 * 0.995**5000)


@pytest.mark.parametrize(
    "override, field",
    [
        ("train.method=gi", "train.method was replaced by train.team"),
        ("train.team.router=ppo", "train.team.router"),
        ("train.batch_episodes=2000", "train.optim.batch_episodes"),
        ("train.no_such_key=1", "train.no_such_key"),
        ("train.decay=1.5", "train.explore.decay"),
        ("train.tau_actor=0", "train.optim.tau_actor"),
    ],
)
def test_bad_config_names_the_field(override: str, field: str) -> None:
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        load_run_config(None, [override])


def test_aec_collector_limits() -> None:
    with pytest.raises(ConfigError, match="episodes_per_collect"):
        load_run_config(None, ["train.collector=aec", "train.episodes_per_collect=4"])
    gi = load_run_config(None, ["train.collector=aec"]).with_method("gi")  # heuristic parts drive the AEC env too
    assert gi.method == "gi" and gi.train.loop.collector == "aec"


def test_shipped_run_configs_load() -> None:
    default = load_run_config(REPO / "configs" / "default.yaml")
    assert default.method == "hdrl_moe" and default.train.loop.episodes == 5000
    assert default.train == TrainConfig()  # the main job runs the documented defaults
    assert default == load_run_config(None)  # `marl-uav run` with or without --config: one scenario
    for path in sorted((REPO / "configs" / "train").glob("*.yaml")):
        cfg = load_run_config(path)
        if path.stem in PRESETS:  # a preset file is its method's preset, nothing else
            assert cfg == load_run_config(None).with_method(path.stem) and cfg.method == path.stem
    assert set(PRESETS) <= {p.stem for p in (REPO / "configs" / "train").glob("*.yaml")}


def test_train_and_evaluate_commands(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli"
    args = ["train", "--out", str(out), "--no-progress"] + [a for s in TINY for a in ("--set", s)]
    assert main(args) == 0
    assert main(args) == 2  # refuses to overwrite a run without --resume
    assert "--resume" in capsys.readouterr().err
    assert main([*args, "--resume"]) == 0
    capsys.readouterr()
    assert main(["evaluate", str(out), "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["method"] == "hdrl_moe" and ev["episodes"] == 4
    assert {"local_only", "genie", "ceiling", "genie_reference_path", "genie_policy_path"} <= set(ev["bounds"])
    assert "headroom" in ev["metrics"]
    assert "evaluation" in json.loads((out / "metrics.json").read_text())
    assert main(["evaluate", str(tmp_path)]) == 2  # not a run directory: a clean error


def test_run_command_smoke(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "main"
    args = ["run", "--out", str(out), "--no-progress"] + [a for s in TINY for a in ("--set", s)]
    assert main(args) == 0
    text = capsys.readouterr().out
    for name in ("hdrl_moe", "ft", "gi", "local_only", "genie", "ceiling"):
        assert name in text
    files = {p.name for p in out.iterdir()}
    assert {"config.yaml", "metrics.json", "comparison.md", "trajectories.png", "training_curve.png"} <= files
    assert {"hdrl_moe", "ft", "gi"} <= files
    metrics = json.loads((out / "metrics.json").read_text())
    assert {"hdrl_moe", "ft", "gi"} <= set(metrics["methods"])
    assert {"local_only", "genie", "ceiling"} <= set(metrics["bounds"])
    assert main(["evaluate", str(out)]) == 2  # the run's top directory holds no policy: a clean error
    assert "subdirectories" in capsys.readouterr().err
