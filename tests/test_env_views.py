"""The parallel and joint views: PettingZoo's parallel harness, the `is_due` flag, the SuperSuit
chain on box actions, Gymnasium's env checker, and the joint action layout."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import marl_uav
from marl_uav.envs.spaces import BoundedBox, expert_bin

BASE = ["data.table=synthetic", "data.synthetic_samples=200"]
K3 = [*BASE, "gds.count=3", "offload.max_offload=2"]
NS5 = [*BASE, "timing.n_sync=5", "timing.n_local=2"]


@pytest.fixture(autouse=True)
def _quiet() -> None:
    warnings.filterwarnings("ignore", module="pettingzoo")
    warnings.filterwarnings("ignore", module="supersuit")


@pytest.mark.parametrize("ov", [K3, NS5, [*BASE, "gds.count=16", "offload.max_offload=8"]])
@pytest.mark.parametrize("box", [False, True])
def test_parallel_harness(ov: list[str], box: bool) -> None:
    from pettingzoo.test import parallel_api_test, parallel_seed_test

    parallel_api_test(marl_uav.parallel_env(overrides=ov, box_actions=box), num_cycles=200)
    parallel_seed_test(lambda: marl_uav.parallel_env(overrides=ov, box_actions=box), num_cycles=200)


def test_is_due_flag_and_episode_end() -> None:
    env = marl_uav.parallel_env(overrides=NS5)
    obs, infos = env.reset(seed=0)
    sch = env.world.schedule
    n = 0
    while env.agents:
        assert obs["uav"][-1] == 1.0
        for a in env.agents[1:]:
            assert obs[a][-1] == float(sch.is_decision(n)), (a, n)
        assert set(infos) == set(env.agents)
        actions = {a: env.action_space(a).sample() for a in env.agents}
        if not sch.is_decision(n):
            actions["router"] = None  # not due: ignored, even if invalid
        obs, rew, term, trunc, infos = env.step(actions)
        n += 1
        assert len(set(rew.values())) == 1 and not any(trunc.values())
        assert all(term.values()) == (n == sch.num_slots)
    assert n == sch.num_slots and env.agents == []
    with pytest.raises(ValueError, match="episode is over"):
        env.step({})


def test_box_actions_spaces_and_binning() -> None:
    env = marl_uav.raw_env(overrides=K3, box_actions=True)
    w = len(env.scenario.offload.ratios)
    for a in env.possible_agents:
        assert isinstance(env.action_space(a), BoundedBox)
    assert env.action_space("expert_0").shape == (1,)
    assert [expert_bin(x, w) for x in (0.0, 0.249, 0.25, 0.5, 0.74, 0.75, 1.0)] == [0, 0, 1, 2, 2, 3, 3]


def test_supersuit_vector_chain() -> None:
    import supersuit as ss

    def chain(clip: bool):
        pe = marl_uav.parallel_env(overrides=K3, box_actions=True)
        pe = ss.pad_observations_v0(pe)
        if clip:  # explicit per-agent clipping, for policies that emit the padded (union) box
            pe = ss.clip_actions_v0(pe)
        pe = ss.pad_action_space_v0(pe)
        ve = ss.pettingzoo_env_to_vec_env_v1(pe)
        return ve, ss.concat_vec_envs_v1(ve, 2, num_cpus=0, base_class="gymnasium")

    # the chain exactly as the spec states it, driven with each agent's own valid actions
    single, ve = chain(clip=False)
    obs, _ = ve.reset(seed=0)
    n_agents = single.num_envs
    assert obs.shape == (2 * n_agents, single.observation_space.shape[0])
    raw = marl_uav.raw_env(overrides=K3, box_actions=True)
    spaces = [raw.action_space(a) for a in raw.possible_agents]
    width = ve.action_space.shape[0]
    rng = np.random.default_rng(0)
    for _ in range(60):  # crosses an episode end (48 slots): the vec env resets itself
        acts = np.zeros((2 * n_agents, width), dtype=np.float32)
        for i in range(2 * n_agents):
            sp = spaces[i % n_agents]
            acts[i, : sp.shape[0]] = rng.uniform(sp.low, sp.high)
        obs, rew, term, trunc, _ = ve.step(acts)
        assert np.all(np.isfinite(obs)) and rew.shape == (2 * n_agents,)
    # with clip_actions_v0, samples of the padded space work too
    _, ve = chain(clip=True)
    ve.reset(seed=1)
    for _ in range(10):
        ve.step(np.stack([ve.action_space.sample() for _ in range(ve.num_envs)]))


def test_joint_env_passes_gymnasium_checker() -> None:
    from gymnasium.utils.env_checker import check_env

    check_env(marl_uav.joint_env(overrides=K3), skip_render_check=False)
    check_env(marl_uav.joint_env(overrides=NS5))


def test_joint_action_layout_and_episode() -> None:
    env = marl_uav.joint_env(overrides=K3)
    k = 3
    assert env.action_space.shape == (1 + 2 * k,)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    steps, done = 0, False
    while not done:
        a = env.action_space.sample()
        decision = info["is_decision"]
        obs, r, done, trunc, info = env.step(a)
        steps += 1
        if decision:
            st = env.unwrapped.sim_state
            if st.slot % env.unwrapped.world.schedule.n_sync != 0:  # the period is still open
                sel = st.selected_BK[0]
                assert sel.sum() == env.unwrapped.scenario.offload.max_offload
                assert np.array_equal(sel, np.isin(np.arange(k), np.argsort(-a[1 : 1 + k], kind="stable")[:2]))
        assert not trunc
    assert steps == env.unwrapped.world.num_slots
    with pytest.raises(ValueError, match="mission is over"):
        env.step(env.action_space.sample())


def test_bounded_box_samples_like_gymnasium_box() -> None:
    from gymnasium import spaces

    for lo, hi in [([-np.pi], [np.pi]), (np.zeros(5), np.ones(5)), ([-np.pi, 0, 0, 0.5], [np.pi, 1, 1, 2])]:
        lo, hi = np.asarray(lo, np.float32), np.asarray(hi, np.float32)
        a, b = BoundedBox(lo, hi), spaces.Box(lo, hi, dtype=np.float32)
        a.seed(3)
        b.seed(3)
        for _ in range(300):
            x, y = a.sample(), b.sample()
            assert x.dtype == y.dtype == np.float32 and np.array_equal(x, y)
    with pytest.raises(ValueError, match="finite bounds"):
        BoundedBox(np.zeros(1), np.array([np.inf]))
