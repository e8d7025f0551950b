"""The one-part Gymnasium views (`marl_uav.single_agent_env`): Gymnasium's checker, parity with
the team run through the sim (the learning agent fed its own heuristic's action plays the team's
episode reward for reward), strict actions, a run directory as the others, and the SB3 recipe."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import marl_uav
from agents.single_agent import gi_parts
from marl_uav.evaluation.rollout import rollout
from marl_uav.sim import observation
from marl_uav.sim.offload import top_u
from tests.conftest import TINY_TRAIN

S = ["data.table=synthetic", "data.synthetic_samples=200"]
SHAPES = [[*S, "gds.count=3", "offload.max_offload=2"], [*S, "gds.count=5", "offload.max_offload=2"]]


@pytest.mark.parametrize("agent", ["router", "experts", "uav"])
@pytest.mark.parametrize("overrides", SHAPES)
def test_gymnasium_check_env(agent: str, overrides: list[str]) -> None:
    env = marl_uav.single_agent_env(agent, overrides=overrides)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no advice either: every Box action is Box(-1, 1)
        check_env(env, skip_render_check=True)


@pytest.mark.parametrize(("agent", "env_id"), [("router", "Router"), ("experts", "Experts"), ("uav", "UAV")])
def test_registered_with_gymnasium_and_sb3s_checker_does_not_warn(agent: str, env_id: str) -> None:
    """`gymnasium.make("marl_uav/<Agent>-v0")` builds the one-part view (keyword arguments passed
    through); SB3's `check_env` passes with warnings as errors (symmetric, normalised Box actions)."""
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    import gymnasium

    env = gymnasium.make(f"marl_uav/{env_id}-v0", overrides=SHAPES[1])
    assert env.unwrapped.agent == agent and env.unwrapped.ep.num_gds == 5
    obs, info = env.reset(seed=3)
    direct = marl_uav.single_agent_env(agent, overrides=SHAPES[1])
    np.testing.assert_array_equal(obs, direct.reset(seed=3)[0])
    if isinstance(env.action_space, gymnasium.spaces.Box):
        assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(env)


def _own_action(env, agent: str) -> np.ndarray:
    """What the others' own part for `agent` would do now (so the episode is the team's)."""
    gi, ep = gi_parts(), env.ep
    world, st = ep.world, ep.state_
    if agent == "router":  # entropies, scaled into the score box (the order, and so the top U, kept)
        h = gi.router.scores(world, st, explore=False)[0]
        return (h / (h.max() + 1.0)).astype(np.float32)
    if agent == "uav":  # θ = π·a
        return np.array([gi.heading_part.heading(world, st, explore=False)[0] / np.pi], dtype=np.float32)
    sel = top_u(gi.router.scores(world, st, explore=False), ep.max_offload)
    return np.where(sel, gi.experts.ratio_indices(world, st, sel, explore=False), 0)[0]


@pytest.mark.parametrize("agent", ["router", "experts", "uav"])
@pytest.mark.parametrize("overrides", SHAPES)
def test_own_heuristic_action_replays_the_teams_episode(agent: str, overrides: list[str]) -> None:
    env = marl_uav.single_agent_env(agent, overrides=overrides)
    for seed in (3, 11):
        obs, info = env.reset(seed=seed)
        total, steps, done = info["reward_before_first_decision"], 0, False
        while not done:
            if agent == "router":
                np.testing.assert_array_equal(obs, observation(env.ep.world, env.ep.state_)[0])
            obs, r, done, trunc, _ = env.step(_own_action(env, agent))
            assert obs in env.observation_space and not trunc
            total, steps = total + r, steps + 1
        team = rollout(env.ep.world, gi_parts(), [info["episode_seed"]])
        assert total == pytest.approx(float(team.reward_BN.sum()), rel=1e-9, abs=1e-9)
        periods = int(env.ep.world.schedule.is_decision_N.sum())
        assert steps == (env.ep.num_slots if agent == "uav" else periods)


def test_bad_actions_are_refused_and_change_nothing() -> None:
    env = marl_uav.single_agent_env("router", overrides=SHAPES[0])
    env.reset(seed=0)
    slot = env.ep.slot
    for bad in (np.array([0.5, 2.0, 0.1], np.float32), np.array([0.5, np.nan, 0.1], np.float32), np.zeros(2)):
        with pytest.raises(ValueError, match=r"router: expected an action in Box\(-1.0, 1.0"):
            env.step(bad)
        assert env.ep.slot == slot and not env.ep.state_.selected_BK.any()
    ex = marl_uav.single_agent_env("experts", overrides=SHAPES[0])
    ex.reset(seed=0)
    slot = ex.ep.slot
    for bad in (np.array([0, 9, 0]), np.array([0.0, 1.7, 0.0])):  # out of Ω; a float index (not truncated)
        with pytest.raises(ValueError, match=r"experts: expected an action in MultiDiscrete"):
            ex.step(bad)
        assert ex.ep.slot == slot
    with pytest.raises(ValueError, match="agent: expected one of"):
        marl_uav.single_agent_env("expert_0", overrides=SHAPES[0])
    with pytest.raises(ValueError, match="others: expected a ComposedTeam"):
        marl_uav.single_agent_env("router", others=object(), overrides=SHAPES[0])
    with pytest.raises(ValueError, match="reset: options are not used"):
        env.reset(options={"x": 1})


def test_a_run_directory_as_the_others(tmp_path) -> None:
    from marl_uav.training.config import load_run_config
    from marl_uav.training.trainer import train

    run = train(load_run_config(None, TINY_TRAIN), tmp_path / "run", progress=False)
    env = marl_uav.single_agent_env("router", others=run)
    assert env.ep.num_gds == 3 and env.ep.num_slots == 13  # the run's own scenario
    obs, _ = env.reset(seed=0)
    done = False
    while not done:
        obs, r, done, _, _ = env.step(env.action_space.sample())
        assert np.isfinite(r)


def test_sb3_router_recipe_trains_and_is_evaluated_beside_its_team() -> None:
    pytest.importorskip("stable_baselines3")
    from examples import sb3_router

    out = sb3_router.main(steps=240, seed=0, overrides=SHAPES[0], eval_episodes=8)
    assert out["timesteps"] >= 240
    assert set(out["accuracy"]) == {"sb3_router", "others"}
    assert all(0.0 <= a <= 1.0 for a in out["accuracy"].values())
