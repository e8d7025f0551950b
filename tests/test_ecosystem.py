"""The recipes in examples/ (docs/ecosystem.md), run at tiny budgets, and what each library reads
from the env. A library that is not installed skips its tests: CI installs the `ecosystem` extra
(SB3, TorchRL); Tianshou and RLlib (`pip install -e ".[tianshou]"`, `".[rllib]"`) were run by hand,
see docs/ecosystem.md for the versions."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import marl_uav

S = ["data.table=synthetic", "data.synthetic_samples=200"]


@pytest.fixture(autouse=True)
def _quiet(one_thread: None) -> None:
    """The libraries' own deprecation chatter off; torch on one thread (`one_thread`)."""
    warnings.filterwarnings("ignore", module="pettingzoo")
    warnings.filterwarnings("ignore", module="supersuit")
    warnings.filterwarnings("ignore", module="torchrl")


def test_sb3_ppo_through_supersuit_on_the_parallel_box_view() -> None:
    pytest.importorskip("stable_baselines3")
    from examples import sb3_ppo_parallel

    out = sb3_ppo_parallel.main(steps=256, seed=0, overrides=S)
    venv = out["venv"]
    n_agents = 2 + 4  # uav, router, 4 experts; 2 envs
    assert out["timesteps"] >= 256 and venv.num_envs == 2 * n_agents
    assert np.all(venv.action_space.low == -1) and np.all(venv.action_space.high == 1)
    a = out["action"]
    assert a.shape == (2 * n_agents, venv.action_space.shape[0]) and np.all(np.abs(a) <= 1)


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_sb3_td3_and_sac_on_the_joint_view(algo: str) -> None:
    pytest.importorskip("stable_baselines3")
    from examples import sb3_joint

    out = sb3_joint.main(steps=120, seed=0, algo=algo, overrides=S)
    assert out["timesteps"] == 120
    assert np.isfinite(out["mean_return"]) and out["mean_return"] < 0  # the team reward is a cost


def _torchrl_episode(reward_at_turn: bool):
    """One AEC episode through TorchRL's PettingZooWrapper with random actions."""
    pytest.importorskip("torchrl")
    from examples.torchrl_ppo import make_env

    env = make_env("aec", S, seed=4, reward_at_turn=reward_at_turn)
    td = env.rollout(max_steps=1000)  # stops at the mission's end
    return env, td


def _replay_last(env, td) -> tuple[list[float], list[float]]:
    """Replay TorchRL's actions on a reward_at_turn=False env; last()'s reward at each router turn
    (the return since its own last turn) and the episode's team rewards."""
    groups = env.group_map
    aec = marl_uav.env(overrides=S, box_actions=True, reward_at_turn=False)
    aec.reset(seed=env._env.unwrapped.episode_seed)
    router_last, team, t = [], [], 0
    for agent in aec.agent_iter():
        _, r, term, _, _ = aec.last()
        if term:
            aec.step(None)
            continue
        g = next(g for g, members in groups.items() if agent in members)
        i = groups[g].index(agent)
        assert bool(td[g, "mask"][t, i]), (t, agent)  # TorchRL's mask names the acting agent
        if agent == "router":
            router_last.append(float(r))
        aec.step(td[g, "action"][t, i].numpy())
        if agent == "uav":
            team.append(aec.unwrapped.rewards["uav"])
        t += 1
    assert t == td.batch_size[0]
    return router_last, team


def test_torchrl_router_reward_at_its_own_turns_equals_last() -> None:
    """The default: TorchRL's router reward at each of its turns is the return since its previous
    turn (what last() shows there with reward_at_turn=False)."""
    env, td = _torchrl_episode(reward_at_turn=True)
    router_last, team = _replay_last(env, td)
    acted = td["router", "mask"][:, 0]
    got = td["next", "router", "reward"][:, 0, 0][acted].double().numpy()
    assert len(got) == len(router_last) == int(np.sum(env._env.unwrapped.world.schedule.is_decision_N))
    assert np.allclose(got, router_last, rtol=1e-6, atol=1e-7)
    assert np.any(np.asarray(router_last[1:]) < 0)  # real returns, not zeros
    # nothing is lost: each agent's TorchRL rewards add up to the episode return (float32 sums)
    for g in env.group_map:
        sums = td["next", g, "reward"][..., 0].double().sum(0).numpy()
        assert np.allclose(sums, sum(team), rtol=1e-5), g


def test_torchrl_slot_mode_router_gets_zero_at_its_own_turns_but_the_info_carries_it() -> None:
    """Why reward_at_turn=True is the default: with reward_at_turn=False the router's own steps carry
    0; the info return_since_last_turn recorded at the step before each router turn is last()'s value."""
    env, td = _torchrl_episode(reward_at_turn=False)
    router_last, _ = _replay_last(env, td)
    acted = td["router", "mask"][:, 0]
    assert np.all(td["next", "router", "reward"][:, 0, 0][acted].numpy() == 0)
    idx = np.flatnonzero(acted.numpy())
    info = td["next", "router", "info", "return_since_last_turn"][:, 0].double().numpy()
    before = np.array([info[i - 1] if i > 0 else 0.0 for i in idx])
    assert np.allclose(before, router_last, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("view", ["aec", "parallel"])
def test_torchrl_ppo_recipe_trains_every_group_on_its_own_steps(view: str) -> None:
    pytest.importorskip("torchrl")
    import torch

    from examples import torchrl_ppo

    out = torchrl_ppo.main(steps=512, seed=0, view=view, overrides=S)
    n = out["trained_samples"]
    assert all(v > 0 for v in n.values()), n
    # the router acts once per period (every 4th slot): far fewer samples than the uav
    assert n["router"] < n["uav"] / 2, n
    td = out["env"].rollout(5, policy=out["policy"])
    for g in out["env"].group_map:
        assert torch.all(td[g, "action"].abs() <= 1), g


def test_tianshou_ppo_recipe_on_the_box_view() -> None:
    pytest.importorskip("tianshou")
    from examples import tianshou_ppo

    out = tianshou_ppo.main(steps=256, seed=0, overrides=S, steps_per_collect=128)
    assert out["collected"] >= 256 and out["updates"] >= 2
    assert out["agents"] == ["uav", "router", "expert_0", "expert_1", "expert_2", "expert_3"]


@pytest.mark.parametrize("view", ["aec", "parallel"])
def test_rllib_ppo_recipe(view: str) -> None:
    pytest.importorskip("ray.rllib")
    from examples import rllib_ppo

    out = rllib_ppo.main(iterations=1, seed=0, overrides=S, batch=256, view=view)
    sampled = out["results"][0]["env_runners"]["num_agent_steps_sampled"]
    # the router once per period (every 4th slot), the uav every slot: on the AEC env turn by
    # turn, on the parallel env because due_only asks only the due agents
    assert 0 < sampled["router"] < sampled["uav"] / 2, sampled
    assert np.isfinite(out["results"][0]["env_runners"]["episode_return_mean"])


def test_rllib_wrappers_render_the_envs() -> None:
    """RLlib's wrappers call `render(render_mode)` positionally on the env they wrap."""
    pytest.importorskip("ray.rllib")
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv, PettingZooEnv

    for env in (
        PettingZooEnv(marl_uav.env(overrides=S, render_mode="rgb_array")),
        ParallelPettingZooEnv(marl_uav.parallel_env(overrides=S, render_mode="rgb_array", due_only=True)),
    ):
        env.reset(seed=0)
        frame = env.render()
        assert frame.dtype == np.uint8 and frame.ndim == 3


def test_the_consumer_table_is_what_each_installed_library_reads() -> None:
    """docs/ecosystem.md's consumer table, regenerated: for every installed library at least 3 in 4
    of the router's and the experts' used steps carry a decision's return (non-zero with λ = 0)
    with the switches its recipe uses, with the counts the committed table shows
    (`python -m examples.consumer_table --write` rewrites it). A library that is not installed is
    skipped: its committed row stays as measured elsewhere (RLlib's: by CI's RLlib step)."""
    from examples import consumer_table as ct

    results = ct.measure()
    rows = ct.committed_rows()
    assert set(rows) == {name for name, *_ in ct.LIBRARIES}
    assert results["PettingZoo `last()`"] is not None  # a dependency of the env: always measured
    for name, got in results.items():
        if got is None:
            continue
        _, counts = got
        for group in ("router", "experts"):  # at least 3 in 4 of a group's used steps carry a decision's return
            assert 0 < 4 * counts[group][0] >= 3 * counts[group][1], (name, group, counts)
            assert counts[group][0] <= counts[group][1], (name, group, counts)
        assert f"| {ct._cell(counts['router'])} | {ct._cell(counts['experts'])} |" in rows[name], (name, counts)


def test_a_recipe_runs_from_any_working_directory(tmp_path) -> None:
    pytest.importorskip("stable_baselines3")
    import subprocess
    import sys
    from pathlib import Path

    recipe = Path(__file__).resolve().parents[1] / "examples" / "sb3_joint.py"
    cmd = [sys.executable, str(recipe), "--algo", "td3", "--steps", "8", "--synthetic"]
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.startswith("td3: 8 steps")
    help_text = subprocess.run([*cmd[:2], "--help"], cwd=tmp_path, capture_output=True, text=True, timeout=300).stdout
    assert "agent-steps" in " ".join(help_text.split())
