"""Flight plans (`train.team.heading: planned`, ours; `agents.flight_plans`): the plain flights a
UAV can declare, the outlook that follows a declared plan (`observation.outlook_of: plan`), the
successive-halving planner, and training and loading a planned team."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from agents.base import ComposedTeam
from agents.flight_planner import FlightPlanner
from agents.flight_plans import FlightPlan, declared_paths, flown_path, plain_flights, within_duty
from agents.heuristics import FlyTo, GreedyEntropyRouter, MaxFeasibleRatio, ReferenceFollower
from agents.team import build_team
from marl_uav.evaluation.rollout import rollout
from marl_uav.runs.evaluate import load_policy
from marl_uav.runs.part_swap import learned_groups, swapped
from marl_uav.schema import ConfigError
from marl_uav.sim import World, reset
from marl_uav.sim.geometry import path_deviation
from marl_uav.sim.observe import declare_plan, duty_outlook, observation, plan_outlook
from marl_uav.training.build import build_learner
from marl_uav.training.config import load_run_config
from marl_uav.training.flight_planning import plan_eval_seeds, score_plans
from marl_uav.training.trainer import train

from .conftest import TINY_PLANNED, TINY_RUN_SCENARIO, TINY_TRAIN

PLANNED = TINY_PLANNED


def _world(*over: str) -> World:
    cfg = load_run_config(None, [*TINY_RUN_SCENARIO, *(f"scenario.{o}" for o in over)])
    return World.build(cfg.scenario, split="test")


def test_plain_flights_are_the_reference_the_probes_and_the_hover_lattice() -> None:
    world = _world()
    names = [n for n, _ in plain_flights(world, 3)]
    k = world.num_gds
    assert names[0] == "reference" and names[1 : 1 + k] == [f"probe:gd{i}" for i in range(k)]
    assert len(names) == 1 + k + 9 and all(n.startswith("hover:(") for n in names[1 + k :])
    with pytest.raises(ValueError, match="need a hover grid of >= 1 point a side, got 0"):
        plain_flights(world, 0)


def test_a_plan_flies_its_declared_path_in_every_episode() -> None:
    world = _world()
    for name, part in plain_flights(world, 2):
        plan = FlightPlan.of(world, name, part)
        team = ComposedTeam(plan, GreedyEntropyRouter(), MaxFeasibleRatio())
        flown = rollout(world, team, [0, 7, 31]).traj_BN2
        assert np.array_equal(flown, np.repeat(plan.planned_path_N2[None], 3, axis=0)), name
        assert np.array_equal(declared_paths(team, 3), flown)
    assert declared_paths(ComposedTeam(FlyTo((0.0, 0.0)), GreedyEntropyRouter(), MaxFeasibleRatio()), 2) is None


def test_the_plan_outlook_follows_the_declared_plan() -> None:
    world = _world("observation.outlook=true", "observation.outlook_of=plan")
    k, p = world.num_gds, world.schedule.num_periods
    ref = world.ref_xy_N2
    assert np.allclose(plan_outlook(world, ref[None])[0], duty_outlook(world), atol=1e-6)
    probe = flown_path(world, FlyTo(tuple(float(v) for v in world.gd_xy_K2[0])))
    st = reset(world, [0, 1])
    before = observation(world, st)
    assert np.array_equal(before[:, -2 * k :], np.repeat(duty_outlook(world)[:1], 2, axis=0))  # none declared: duty
    declare_plan(world, st, np.stack([ref, probe]))
    out = plan_outlook(world, probe[None])[0]
    assert out.shape == (p, 2 * k)
    assert not np.allclose(out, duty_outlook(world))  # the probe changes GD 0's window capacity
    now = observation(world, st)
    assert np.allclose(now[0, -2 * k :], duty_outlook(world)[0], atol=1e-6)
    assert np.array_equal(now[1, -2 * k :], out[0])
    assert np.array_equal(now[:, : -2 * k], before[:, : -2 * k])  # only the outlook columns change


@pytest.mark.parametrize(
    "plans, slot, message",
    [
        ("shape", 0, r"expected plans of shape \(2, 13, 2\) \(one flight per episode\), got \(1, 13, 2\)"),
        ("nan", 0, "the plans hold non-finite positions"),
        ("ok", 1, "a flight plan is declared at slot 0, before the episode runs; at slot 1"),
    ],
)
def test_a_bad_plan_is_refused_and_changes_nothing(plans: str, slot: int, message: str) -> None:
    world = _world("observation.outlook=true", "observation.outlook_of=plan")
    st = reset(world, [0, 1])
    st.slot = slot
    traj = np.repeat(world.ref_xy_N2[None], 2, axis=0)
    if plans == "shape":
        traj = traj[:1]
    elif plans == "nan":
        traj[1, 4, 0] = np.nan
    with pytest.raises(ValueError, match=message):
        declare_plan(world, st, traj)
    assert st.plan_outlook_BPC is None


def test_only_plans_within_d_max_are_candidates() -> None:
    world = _world()
    plans = [FlightPlan.of(world, n, p) for n, p in plain_flights(world, 3)]
    d_dev = path_deviation(np.stack([p.planned_path_N2 for p in plans]), world.ref_xy_N2)
    assert len(within_duty(world, plans)) == len(plans)  # d_max = 800 m: every plain flight
    tight = _world("reward.d_max_m=210")
    kept = within_duty(tight, plans)
    assert kept[0].name == "reference" and 1 < len(kept) < len(plans)
    assert [p.name for p in kept[1:]] == [p.name for p, d in zip(plans[1:], d_dev[1:]) if d <= 210.0]
    cfg = load_run_config(None, [*TINY_TRAIN, *PLANNED, "scenario.reward.d_max_m=210"])
    learner, w = build_learner(cfg)  # the planner a run builds holds the same selection
    expected = within_duty(w, [FlightPlan.of(w, n, p) for n, p in plain_flights(w, cfg.train.plan.plan_grid)])
    assert learner.policy.plan is not None and learner.policy.plan.names == tuple(p.name for p in expected)
    assert len(expected) < 1 + w.num_gds + 1


def _planner(world: World, explore: int) -> FlightPlanner:
    return FlightPlanner([FlightPlan.of(world, n, p) for n, p in plain_flights(world, 1)], explore)


def test_successive_halving_flies_the_live_plans_round_robin_and_keeps_the_better_half() -> None:
    world = _world()
    value = np.array([0.0, 3.0, 1.0, 5.0, 2.0])  # plan 3 is the best, plan 1 the second
    planner = _planner(world, 16)  # 5 plans, 3 rounds: episodes 0-4, 5-9, 10-15
    assert planner.rounds == 3 and [planner.boundary(r) for r in range(4)] == [0, 5, 10, 16]
    assert planner.leader() == 0  # before any score: the reference path
    # a policy saved before any round closed holds no NaN (`load_policy` refuses non-finite tensors)
    assert all(t.isfinite().all() for t in planner.state_dict().values() if t.is_floating_point())
    flown = []
    for e in range(16):
        if planner.due(e):
            planner.close_round(value[planner.live()])
        flown.append(planner.assign(e))
        planner.record(flown[-1], np.array([-1.0]))
    assert flown == [0, 1, 2, 3, 4] + [1, 3, 4, 1, 3] + [1, 3, 1, 3, 1, 3]
    assert not planner.due(15) and planner.due(16)
    with pytest.raises(ValueError, match="round 2 ended before episode 16; close it first"):
        planner.assign(16)
    planner.close_round(value[planner.live()])
    assert planner.live().tolist() == [3] and planner.assign(16) == planner.assign(999) == 3
    summary = planner.summary()
    assert summary["chosen"] == "probe:gd2" and summary["round"] == summary["rounds"] == 3
    assert [summary["plans"][n]["episodes"] for n in planner.names] == [1, 6, 1, 6, 2]
    assert summary["plans"]["probe:gd2"]["score"] == 5.0
    # a planner restored from the state continues identically (resume)
    again = _planner(world, 16)
    again.load_state_dict(planner.state_dict())
    assert again.assign(20) == 3 and again.summary() == summary


def test_a_round_closes_only_with_one_finite_score_per_live_plan() -> None:
    planner = _planner(_world(), 16)
    for bad in ([1.0, 2.0], [1.0, 2.0, np.nan, 0.0, 0.0]):
        with pytest.raises(ValueError, match="expected 5 finite scores"):
            planner.close_round(np.array(bad))
    assert int(planner.round) == 0 and planner.live().tolist() == [0, 1, 2, 3, 4]  # refused: unchanged
    with pytest.raises(ValueError, match="probe:gd0's returns hold non-finite values"):
        planner.record(1, np.array([np.inf]))
    assert int(planner.counts[1]) == 0


def test_plans_are_scored_by_the_deterministic_team_flying_them() -> None:
    cfg = load_run_config(None, [*TINY_TRAIN, *PLANNED])
    learner, world = build_learner(cfg)
    actors = build_team(cfg.train.team, learner.policy)
    planner = learner.policy.plan
    assert planner is not None
    seeds = plan_eval_seeds(cfg)
    assert len(seeds) == cfg.train.plan.plan_eval_episodes and seeds == plan_eval_seeds(cfg)
    scores = score_plans(world, actors, planner, seeds)
    for i, plan in enumerate(planner.plans):
        team = dataclasses.replace(actors.frozen(), heading_part=plan).policy()
        assert scores[i] == rollout(world, team, seeds).reward_BN.sum(axis=1).mean()
    assert len(set(scores.tolist())) > 1  # the flights differ in return


def test_a_planner_needs_a_first_round_covering_its_plans() -> None:
    with pytest.raises(ValueError, match="fewer episodes than its 5 plans"):
        _planner(_world(), 12)


def test_a_planned_team_trains_deterministically_and_loads_its_chosen_plan(tmp_path: Path) -> None:
    cfg = load_run_config(None, [*TINY_TRAIN, *PLANNED])
    runs = [train(cfg, tmp_path / name, progress=False) for name in ("a", "b")]
    metrics = [json.loads((r / "metrics.json").read_text())["training"] for r in runs]
    assert metrics[0]["parameter_hash"] == metrics[1]["parameter_hash"]
    plan = metrics[0]["flight_plan"]
    assert plan["round"] == plan["rounds"] == 3
    assert sum(v["episodes"] for v in plan["plans"].values()) == 15
    assert plan["plans"][plan["chosen"]]["score"] is not None
    assert sum(v["live"] for v in plan["plans"].values()) == 1 and plan["plans"][plan["chosen"]]["live"]
    _, team = load_policy(runs[0])
    assert isinstance(team, ComposedTeam) and isinstance(team.heading_part, FlightPlan)
    assert team.heading_part.name == plan["chosen"]
    assert learned_groups(cfg) == ["router", "experts", "heading"]  # the part swap weighs the plan too
    assert isinstance(swapped(team, "heading").heading_part, ReferenceFollower)


@pytest.mark.parametrize(
    "over, message",
    [
        (["train.plan_grid=0"], r"train.plan.plan_grid: must be >= 1 \(hover points a side\), got 0"),
        (["train.plan_explore=0"], r"train.plan.plan_explore: must lie in \(0, 1\], got 0"),
        (["train.plan_explore=0.4"], "6 exploration episodes over 3 halving rounds give the first round fewer"),
        (["train.episodes_per_collect=3"], "set train.loop.episodes_per_collect=1, got 3"),
        (["train.plan_eval_episodes=0"], "train.plan.plan_eval_episodes: must be >= 1, got 0"),
        (["train.collector=aec"], "planned declares its flight plan to the batched collector"),
        (
            ["scenario.observation.outlook=false", "train.expert_mask=none"],
            "observation.outlook_of: plan shapes the outlook columns; set observation.outlook=true",
        ),
    ],
)
def test_bad_plan_settings_are_one_line_errors(over: list[str], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_run_config(None, [*TINY_TRAIN, *PLANNED, *over])


def test_a_team_trained_on_expected_errors_is_deterministic_and_differs_from_the_cross_entropy_one(
    tmp_path: Path,
) -> None:
    # scenario.reward.inference (the structured_accuracy recipe's loss): the same seed gives the
    # same parameters, and the loss reaches the learner (another reward, other parameters).
    over = [*TINY_TRAIN, *PLANNED]
    cfg = load_run_config(None, [*over, "scenario.reward.inference=expected_errors"])
    runs = [train(cfg, tmp_path / name, progress=False) for name in ("a", "b")]
    ce = train(load_run_config(None, over), tmp_path / "ce", progress=False)
    hashes = [json.loads((r / "metrics.json").read_text())["training"]["parameter_hash"] for r in (*runs, ce)]
    assert hashes[0] == hashes[1] != hashes[2]
