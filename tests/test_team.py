"""The team spec: every value of every part trains (or, without a learned part, is evaluated)
through the batched and the AEC collector alike; impossible teams are config errors naming the
fields; run directories from before the team spec load; `marl-uav config` documents every key."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import yaml

from agents.aec import run_aec_episode
from agents.learned import ExplorationNoise
from agents.team import build_team
from agents.team_spec import TeamSpec
from marl_uav.cli import main
from marl_uav.envs.coinference import raw_env
from marl_uav.evaluation import evaluate_team, evaluation_world
from marl_uav.evaluation.rollout import rollout
from marl_uav.runs.evaluate import evaluate_run, load_policy, load_run_dir_config
from marl_uav.schema import ConfigError, describe_fields, to_dict
from marl_uav.sim.geometry import path_deviation
from marl_uav.sim.rng import stream
from marl_uav.training.collector import Exploration, collect_aec, collect_batched
from marl_uav.training.config import RunConfig, load_run_config
from marl_uav.training.rundir import CHECKPOINT, CONFIG
from marl_uav.training.trainer import _Run, train

from .conftest import TINY_TRAIN as TINY

TEAMS: list[dict[str, str]] = [
    {},
    {"heading": "reference_follower", "router": "greedy_entropy", "critics": "decentralised"},
    {"heading": "random", "experts": "max_feasible"},
    {"router": "random", "experts": "fixed_max", "critics": "decentralised"},
    {"router": "greedy_entropy", "experts": "random"},
    {"inference_net": "monolithic", "critics": "decentralised"},
    {"heading": "reference_follower", "router": "random", "experts": "random"},
    {"heading": "serve_selected", "router": "learned", "experts": "max_feasible"},
]
"""With `BATCHED_ONLY`, every value of every part of `TeamSpec` (checked below)."""
BATCHED_ONLY: list[dict[str, str]] = [{"heading": "planned"}]
"""Teams the AEC collector refuses (a planned heading declares its plan to the batched collector):
trained, loaded and evaluated in tests/test_flight_plans.py."""


def _cfg(team: dict[str, str], *extra: str) -> RunConfig:
    return load_run_config(None, [*TINY, *(f"train.team.{k}={v}" for k, v in team.items()), *extra])


def _hash(run_dir: Path) -> str:
    return json.loads((run_dir / "metrics.json").read_text())["training"]["parameter_hash"]


def test_the_teams_cover_every_value_of_every_part() -> None:
    hints = {f.name: f.type for f in dataclasses.fields(TeamSpec) if not f.name.endswith("_kwargs")}
    assert set(hints) == {"heading", "router", "experts", "inference_net", "critics"}
    for name in hints:
        text = describe_fields(TeamSpec)[[f.name for f in dataclasses.fields(TeamSpec)].index(name)].type
        allowed = set(text.removeprefix("one of ").removesuffix(" or str").split(" | "))
        used = {getattr(TeamSpec(**t), name) for t in [*TEAMS, *BATCHED_ONLY]}
        assert used == allowed, name


@pytest.mark.parametrize("team", TEAMS, ids=lambda t: ",".join(f"{k}={v}" for k, v in t.items()) or "hdrl_moe")
def test_every_part_trains_the_same_through_both_collectors(tmp_path: Path, team: dict[str, str]) -> None:
    cfg = _cfg(team)
    spec = cfg.train.team
    # One exploring episode: the AEC env driven agent by agent records exactly the batched arrays.
    run = _Run(cfg)
    parts = run.actors.frozen()
    expl = Exploration(0.3, 0.4, 0.1)
    b1, s1 = collect_batched(run.world, parts, [123], expl, ExplorationNoise(stream(5, "x")), critic_state=True)
    b2, s2 = collect_aec(run.world, parts, 123, expl, ExplorationNoise(stream(5, "x")), critic_state=True)
    assert set(b1.arrays()) == set(b2.arrays()) and "critic_obs_BNC" in b1.arrays()
    for name, a1 in b1.arrays().items():
        np.testing.assert_array_equal(a1, getattr(b2, name), err_msg=name)
    np.testing.assert_array_equal(s1.accuracy_B, s2.accuracy_B)
    # A heuristic part's choices are stored as one-hots (what the critic sees for it).
    if not spec.learns_router:
        np.testing.assert_array_equal(b1.zxi_BPK, b1.xi_BPK)
    if not spec.learns_experts:
        assert set(np.unique(b1.zom_BPKW)) <= {0.0, 1.0} and set(np.unique(b1.zom_BPKW.sum(-1))) <= {0.0, 1.0}
    # Training: the same parameters through either collector; an all-heuristic team is not trained.
    a = train(cfg, tmp_path / "batched", progress=False)
    b = train(_cfg(team, "train.collector=aec"), tmp_path / "aec", progress=False)
    summary = json.loads((a / "metrics.json").read_text())["training"]
    assert summary["trained"] == spec.learns_anything
    if spec.learns_anything:
        assert _hash(a) == _hash(b)
    # Deterministic use: load, evaluate, and drive the AEC env agent by agent along the same path.
    loaded, policy = load_policy(a)
    assert loaded == cfg
    world = evaluation_world(loaded.scenario, loaded.eval)
    m1 = evaluate_team(world, policy, episodes=3, seed=1).metrics
    assert m1 == evaluate_team(world, load_policy(a)[1], episodes=3, seed=1).metrics
    ev = evaluate_run(a)
    assert ev.record()["method"] == cfg.method and "genie_policy_path" in ev.bounds
    env = raw_env(scenario=world.cfg, table=world.table, split=world.split)
    agents, _ = _parts_of(a).agents(env)
    ep = run_aec_episode(env, agents, seed=11)
    policy.reset(11)
    ro = rollout(world, policy, [11])
    np.testing.assert_array_equal(ep.trajectory_N2, ro.traj_BN2[0])
    # the AEC episode's metrics are the batched rollout's
    m = ep.metrics
    assert m["accuracy"] == pytest.approx(float(ro.correct_BPK[0].mean()))
    assert m["offload_share"] == pytest.approx(float(ro.offloaded_BPK[0].mean()))
    assert m["d_dev_m"] == pytest.approx(float(path_deviation(ro.traj_BN2, world.ref_xy_N2)[0]))
    assert m["reward"] == pytest.approx(float(ro.reward_BN[0].sum()))


def test_the_base_docstring_example_runs() -> None:
    import doctest

    import agents.base

    result = doctest.testmod(agents.base, raise_on_error=False, report=True)
    assert result.attempted >= 7 and result.failed == 0


def _parts_of(run_dir: Path) -> Any:
    """The TeamParts of a trained run (the networks of its policy.pt)."""
    from marl_uav.training.build import build_policy_for

    cfg = load_run_dir_config(run_dir)
    policy, _ = build_policy_for(cfg)
    policy.load_state_dict(torch.load(run_dir / "policy.pt", weights_only=True))
    return build_team(cfg.train.team, policy)


def test_mixed_team_commands(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "mixed"
    team = ["train.team.heading=learned", "train.team.router=greedy_entropy", "train.team.experts=learned"]
    args = ["train", "--out", str(out), "--no-progress"] + [a for s in [*TINY, *team] for a in ("--set", s)]
    assert main(args) == 0
    assert "trained team:router=greedy_entropy" in capsys.readouterr().out
    assert main(["evaluate", str(out)]) == 0
    text = capsys.readouterr().out
    assert "| team:router=greedy_entropy |" in text and "genie_policy_path" in text
    out2 = tmp_path / "heuristic"
    none = ["train.team.heading=random", "train.team.router=random", "train.team.experts=random"]
    assert main(["train", "--out", str(out2), "--no-progress"] + [a for s in [*TINY, *none] for a in ("--set", s)]) == 0
    assert "nothing to train" in capsys.readouterr().out
    assert main(["train", "--out", str(out2), "--no-progress"] + [a for s in [*TINY, *none] for a in ("--set", s)]) == 2
    assert "--resume" in capsys.readouterr().err  # an untrained run directory is not overwritten either
    assert main(["evaluate", str(out2), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["method"] == "team:heading=random,router=random,experts=random"


@pytest.mark.parametrize(
    ("overrides", "fields"),
    [
        (["train.team.inference_net=monolithic", "train.team.router=greedy_entropy"], ("inference_net", "router")),
        (["train.team.inference_net=monolithic", "train.team.experts=random"], ("inference_net", "experts")),
        (["train.gating_gradient=straight_through", "train.team.router=random"], ("gating_gradient", "router")),
    ],
)
def test_impossible_teams_are_config_errors_naming_the_fields(overrides: list[str], fields: tuple[str, ...]) -> None:
    with pytest.raises(ConfigError) as err:
        load_run_config(None, overrides)
    assert all(f in str(err.value) for f in fields) and "\n" not in str(err.value)


def test_run_directories_from_before_the_team_spec_load(tmp_path: Path) -> None:
    cfg = load_run_config(None, TINY).with_method("hdrl_ue")
    out = train(cfg, tmp_path / "old", progress=False)
    # Rewrite it as the old trainer wrote it: `train.method`, no team, the scenario as given.
    legacy = to_dict(cfg)
    legacy["scenario"]["observation"]["observe_entropy"] = True
    del legacy["train"]["team"]
    legacy["train"] = {"method": "hdrl_ue", **legacy["train"]}
    (out / CONFIG).write_text(yaml.safe_dump(legacy, sort_keys=False))
    state = torch.load(out / CHECKPOINT, weights_only=True)
    state["config"] = legacy
    torch.save(state, out / CHECKPOINT)
    loaded, _ = load_policy(out)
    assert loaded == cfg and loaded.method == "hdrl_ue"
    assert evaluate_run(out).record()["method"] == "hdrl_ue"
    more = dataclasses.replace(
        cfg, train=dataclasses.replace(cfg.train, loop=dataclasses.replace(cfg.train.loop, episodes=8))
    )
    assert train(more, out, resume=True, progress=False) == out  # the old checkpoint resumes
    # A config given today with train.method is refused with how to convert it, in one line.
    old_yaml = tmp_path / "old.yaml"
    old_yaml.write_text(yaml.safe_dump(legacy))
    with pytest.raises(ConfigError, match=r"train\.method was replaced by train\.team: use --config") as err:
        load_run_config(old_yaml)
    assert "\n" not in str(err.value)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / CONFIG).write_text(yaml.safe_dump({**legacy, "train": {**legacy["train"], "method": "ppo"}}))
    with pytest.raises(ConfigError, match="'ppo' is not one of"):
        load_run_dir_config(bad)


def test_config_command_lists_every_key_with_its_docstring(capsys: pytest.CaptureFixture[str]) -> None:
    docs = describe_fields(RunConfig)
    assert main(["config"]) == 0
    text = capsys.readouterr().out
    lines = text.splitlines()
    heads = [line.split("  ", 1)[0] for line in lines if not line.startswith(" ")]
    assert heads == [d.key for d in docs]  # every key, once, in schema order
    for d in docs:
        assert d.doc, f"{d.key} has no docstring"
        assert d.doc.splitlines()[0] in text
    assert {"train.team.router", "train.loop.episodes", "scenario.offload.ratios", "eval.seed", "run.methods"} <= set(
        heads
    )
    assert main(["config", "train.team.router"]) == 0
    one = capsys.readouterr().out
    assert one.startswith("train.team.router  (one of learned | greedy_entropy | random or str; default: learned)")
    assert "(GI: the U GDs with the highest local entropy)" in one and "train.team.experts" not in one
    assert main(["config", "train.nope"]) == 2
    assert "train.nope" in capsys.readouterr().err
