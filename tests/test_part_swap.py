"""The part-swap test, router agreements and flight value of a trained team
(`marl_uav.runs.part_swap`, issue 21 item 6)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agents.base import ComposedTeam
from agents.heuristics import GreedyEntropyRouter, MaxFeasibleRatio, ReferenceFollower
from marl_uav.evaluation.metrics import agreement, evaluate_team, evaluation_world
from marl_uav.runs.evaluate import load_policy
from marl_uav.runs.part_swap import learned_groups, part_report, swapped
from marl_uav.training.config import load_run_config
from marl_uav.training.trainer import train

from .conftest import TINY_TRAIN


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("parts")
    out = {}
    for name, extra in (("moe", []), ("ft", ["train.team.heading=reference_follower"])):
        cfg = load_run_config(None, [*TINY_TRAIN, "eval.episodes=6", *extra])
        out[name] = train(cfg, root / name, progress=False)
    return out


def test_every_learned_group_is_swapped_for_its_heuristic(runs: dict[str, Path]) -> None:
    cfg, team = load_policy(runs["moe"])
    assert learned_groups(cfg) == ["router", "experts", "heading"]
    assert isinstance(team, ComposedTeam)
    assert isinstance(swapped(team, "router").router, GreedyEntropyRouter)
    assert isinstance(swapped(team, "experts").experts, MaxFeasibleRatio)
    assert isinstance(swapped(team, "heading").heading_part, ReferenceFollower)
    assert swapped(team, "router").experts is team.experts  # the other parts are kept
    with pytest.raises(ValueError, match="unknown group 'uav'"):
        swapped(team, "uav")
    # the swap takes effect: with greedy's router in place every attempt agrees with greedy
    world = evaluation_world(cfg.scenario, cfg.eval)
    res = evaluate_team(world, swapped(team, "router"), episodes=6, seed=cfg.eval.seed)
    assert res.metrics["greedy_agreement"] in (None, 1.0)


def test_part_report_of_a_learned_heading_and_of_ft(runs: dict[str, Path]) -> None:
    rep = part_report(runs["moe"])
    assert set(rep.swapped_accuracy) == {"router", "experts", "heading"}
    for g, w in rep.worth.items():
        assert w == pytest.approx(100 * (rep.accuracy - rep.swapped_accuracy[g]))
    assert 0.0 <= rep.accuracy <= 1.0 and rep.episodes == 6
    d = rep.to_dict()
    assert d["flight_value_points"] == pytest.approx(rep.flight_value)
    ft = part_report(runs["ft"])
    assert set(ft.swapped_accuracy) == {"router", "experts"}
    # FT flies the reference path: bayes_foresight on its flight is bayes_foresight on the path
    assert ft.flight_value == pytest.approx(0.0, abs=1e-12)


def test_part_report_scores_the_swaps_on_the_reward_too(runs: dict[str, Path]) -> None:
    rep = part_report(runs["moe"])
    assert set(rep.swapped_reward_inference) == set(rep.swapped_accuracy)
    for g, w in rep.reward_worth.items():
        assert w == pytest.approx(rep.reward_inference - rep.swapped_reward_inference[g])
    assert rep.reward_inference < 0.0  # −Σ cross-entropies
    shares = [v for v in rep.ratio_vs_fit.values() if v is not None]
    assert shares == [] or sum(shares) == pytest.approx(1.0)


@pytest.mark.parametrize("experts", ["fixed_max", "max_feasible"])
def test_ratios_above_the_flown_windows_fit_are_exactly_the_failed_uploads(experts: str) -> None:
    from agents.heuristics import FixedRatio, RandomHeading
    from marl_uav.evaluation.metrics import ratio_vs_fit

    cfg = load_run_config(None, [*TINY_TRAIN, "eval.episodes=8"])
    world = evaluation_world(cfg.scenario, cfg.eval)
    part = FixedRatio(-1) if experts == "fixed_max" else MaxFeasibleRatio()
    team = ComposedTeam(RandomHeading(), GreedyEntropyRouter(), part)
    res = evaluate_team(world, team, episodes=8, seed=1)
    ro = res.rollout
    shares = ratio_vs_fit(world, ro)
    failed = float(1.0 - ro.upload_ok_BPK[ro.offloaded_BPK].mean())
    assert shares["above_fit"] == pytest.approx(failed, abs=1e-12)
    assert sum(v for v in shares.values() if v is not None) == pytest.approx(1.0)
    if experts == "fixed_max":  # the largest ratio is never below what fits
        assert shares["below_fit"] == 0.0 and failed > 0.0


def test_agreement_counts_the_attempts_the_other_also_makes() -> None:
    a = np.array([[[True, False, True]], [[False, False, True]]])
    b = np.array([[[True, True, False]], [[False, False, True]]])
    assert agreement(a, b) == pytest.approx(2 / 3)
    assert agreement(np.zeros_like(a), b) is None


def test_evaluate_parts_prints_and_records_the_part_report(
    runs: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    import json

    from marl_uav.cli import main

    assert main(["evaluate", str(runs["moe"]), "--parts", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "part swap (points over the heuristic in its place): router " in out
    assert "bayes_foresight on the team's flight" in out and "flight value" in out
    parts = json.loads((runs["moe"] / "metrics.json").read_text())["evaluation"]["parts"]
    assert set(parts["worth_points"]) == {"router", "experts", "heading"}
    assert parts["episodes"] == 6
