"""The parallel and joint views: PettingZoo's parallel harness, the `is_due` flag, the SuperSuit
chain on box actions, Gymnasium's env checker, and the joint action layout."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import marl_uav
from marl_uav.envs.spaces import BoundedBox, expert_bin

BASE = ["scenario.data.table=synthetic", "scenario.data.synthetic_samples=200"]
K3 = [*BASE, "scenario.gds.count=3", "scenario.offload.max_offload=2"]
NS5 = [*BASE, "scenario.timing.n_sync=5", "scenario.timing.n_local=2"]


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


def _used(env, due_before: list[str]) -> list[str]:
    """The agents whose action the step just played used: the uav; at a decision slot the router
    and the experts of the GDs it selected (the period's selection, read from the sim)."""
    if "router" not in due_before:
        return ["uav"]
    sel = env.sim_state.selected_BK[0]
    return ["uav", "router", *(f"expert_{k}" for k in np.flatnonzero(sel))]


@pytest.mark.parametrize("reward_at_turn", [True, False])
def test_is_due_flag_rewards_and_episode_end(reward_at_turn: bool) -> None:
    """is_due at observation index 0 and in the infos; reward_at_turn=True (default): a reward only
    in a step that used the agent's action (the return since its previous used action), 0 for
    ignored actions, the rest at the end; False: the team reward to everyone every step."""
    env = marl_uav.parallel_env(overrides=NS5, reward_at_turn=reward_at_turn)
    obs, infos = env.reset(seed=0)
    sch = env.world.schedule
    n = 0
    since = dict.fromkeys(env.possible_agents, 0.0)
    got = dict.fromkeys(env.possible_agents, 0.0)
    team = 0.0
    while env.agents:
        assert obs["uav"][0] == 1.0 and infos["uav"]["is_due"]
        for a in env.agents[1:]:
            assert obs[a][0] == float(sch.is_decision(n)) == float(infos[a]["is_due"]), (a, n)
        assert set(infos) == set(env.agents)
        due = [a for a in env.agents if obs[a][0] == 1.0]
        actions = {a: env.action_space(a).sample() for a in env.agents}
        if not sch.is_decision(n):
            actions["router"] = None  # not due: ignored, even if invalid
        obs, rew, term, trunc, infos = env.step(actions)
        n += 1
        r = rew["uav"]  # the uav is used every slot: r[n] in both modes
        team += r
        used = _used(env, due)
        if n == sch.num_slots:  # the sim has cleared the period's selection: who acted in the last slot
            used = [a for a in infos if infos[a]["slots_since_last_turn"] == 1]
        for a in used:
            since[a] = 0.0
        for a in since:
            since[a] += r
            got[a] += rew[a]
        end = n == sch.num_slots
        for a in rew:  # return_since_last_turn: the return since the agent's last used action
            assert infos[a]["return_since_last_turn"] == pytest.approx(since[a], rel=1e-12, abs=1e-15), (a, n)
            if not reward_at_turn:
                assert rew[a] == r
            elif a not in used and not end:
                assert rew[a] == 0.0, (a, n)  # an ignored action earns nothing
        assert not any(trunc.values()) and all(term.values()) == end
    assert n == sch.num_slots and env.agents == []
    for a in got:  # nothing is lost: every agent's rewards add up to the episode return
        assert got[a] == pytest.approx(team, rel=1e-12, abs=1e-12), a
    with pytest.raises(ValueError, match="episode is over"):
        env.step({})


@pytest.mark.parametrize("box", [False, True])
def test_parallel_due_only_asks_only_the_agents_whose_action_counts(box: bool) -> None:
    # (PettingZoo's parallel_api_test samples an action for every live agent from its observation,
    # so it cannot drive a due_only env; this test checks the same contract by hand)
    env = marl_uav.parallel_env(overrides=NS5, due_only=True, box_actions=box)
    sch = env.world.schedule
    k = env.world.num_gds
    obs, infos = env.reset(seed=1)
    assert sorted(obs) == sorted(env.possible_agents)  # reset returns every agent (PettingZoo's contract)
    got = dict.fromkeys(env.possible_agents, 0.0)
    asked, n, steps = dict.fromkeys(env.possible_agents, 0), 0, 0
    selected: list[str] = []
    router_done = False
    while env.agents:
        if sch.is_decision(n) and not router_done:
            due = ["router"]
        elif sch.is_decision(n):
            due = [*selected, "uav"]
            sel = np.array([f"expert_{i}" in selected for i in range(k)], dtype=np.float32)
            assert np.array_equal(obs["uav"][1:][-2 * k : -k], sel)  # the uav sees this period's ξ
        else:
            due = ["uav"]
        if steps > 0:
            assert sorted(obs) == sorted(infos) == sorted(due), (n, steps)
        assert all(obs[a][0] == 1.0 and infos[a]["is_due"] for a in due)
        for a in due:
            asked[a] += 1
        # only the asked agents act (the others are not even in the dict)
        obs, rew, term, trunc, infos = env.step({a: env.action_space(a).sample() for a in due})
        steps += 1
        if due == ["router"]:
            assert env.sim_state.slot == n  # the router's step: the world waits for the experts
            selected = sorted(a for a in obs if a.startswith("expert_"))
            assert len(selected) == env.scenario.offload.max_offload
            router_done = True
        else:
            n += 1
            router_done = False
        for a, r in rew.items():
            got[a] += r
        assert set(term) == set(env.possible_agents)
    # every agent is returned at the end; each one's rewards add up to the episode return (the
    # uav's, r[n] of every slot: test_env_parity checks them against the batched sim)
    assert sorted(rew) == sorted(env.possible_agents)
    team = got["uav"]
    for a in env.possible_agents:
        assert got[a] == pytest.approx(team, rel=1e-12, abs=1e-12), a
    decisions = int(np.sum(sch.is_decision_N))
    assert asked["uav"] == sch.num_slots and asked["router"] == decisions
    assert sum(asked[f"expert_{i}"] for i in range(k)) == decisions * env.scenario.offload.max_offload


def test_box_actions_spaces_and_binning() -> None:
    env = marl_uav.raw_env(overrides=K3, box_actions=True)
    w = len(env.scenario.offload.ratios)
    for a in env.possible_agents:
        sp = env.action_space(a)
        assert isinstance(sp, BoundedBox) and np.all(sp.low == -1) and np.all(sp.high == 1), a
    assert env.action_space("expert_0").shape == (1,) and env.action_space("router").shape == (3,)
    assert [expert_bin(x, w) for x in (-1.0, -0.51, -0.5, 0.0, 0.49, 0.5, 1.0)] == [0, 0, 1, 2, 2, 3, 3]
    # every observation entry of every agent (and the state) is declared on one common range
    lows = {float(v) for a in env.possible_agents for v in env.observation_space(a).low} | set(
        env.state_space.low.tolist()
    )
    highs = {float(v) for a in env.possible_agents for v in env.observation_space(a).high} | set(
        env.state_space.high.tolist()
    )
    assert len(lows) == len(highs) == 1 and lows.pop() <= 0.0 and highs.pop() >= 1.0
    # theta = pi * a: a = 0.5 heads along +y, exactly as theta = pi / 2 does in the Discrete view
    box, rad = marl_uav.raw_env(overrides=K3, box_actions=True), marl_uav.raw_env(overrides=K3)
    box.reset(seed=0)
    rad.reset(seed=0)
    box.step(np.array([0.5], np.float32))
    rad.step(np.array([np.pi * 0.5]))
    assert np.array_equal(box.infos["uav"]["uav_xy"], rad.infos["uav"]["uav_xy"])
    assert np.array_equal(box.sim_state.q_B2, rad.sim_state.q_B2)


def supersuit_chain(n_envs: int = 2, **kw):
    import supersuit as ss

    pe = marl_uav.parallel_env(overrides=K3, box_actions=True, **kw)
    pe = ss.pad_observations_v0(pe)
    pe = ss.pad_action_space_v0(pe)
    pe = ss.agent_indicator_v0(pe)
    return pe, ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(pe), n_envs, num_cpus=0, base_class="gymnasium")


def test_supersuit_vector_chain_needs_no_clip_or_normalise_wrapper() -> None:
    from pettingzoo.test import parallel_api_test

    pe, ve = supersuit_chain()
    parallel_api_test(pe, num_cycles=200)  # the padded, indicated env is still a valid parallel env
    obs, _ = ve.reset(seed=0)
    n_agents = len(pe.possible_agents)
    assert obs.shape == (2 * n_agents, ve.observation_space.shape[0]) and ve.num_envs == 2 * n_agents
    assert np.all(ve.action_space.low == -1) and np.all(ve.action_space.high == 1)
    assert np.all(obs[:, 0] == obs[:, 0].astype(bool))  # is_due stays at index 0
    for _ in range(60):  # crosses an episode end (48 slots): the vec env resets itself
        # samples of the padded space are valid for every agent: no clip wrapper
        obs, rew, term, trunc, _ = ve.step(np.stack([ve.action_space.sample() for _ in range(ve.num_envs)]))
        assert rew.shape == (2 * n_agents,)
        # the agent indicator and the padding stay inside the declared observation space
        assert all(ve.observation_space.contains(o) for o in obs)


def test_joint_env_passes_gymnasium_and_sb3_checkers_without_warnings(monkeypatch: pytest.MonkeyPatch) -> None:
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # the render check opens a (dummy) human window too
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for ov in (K3, NS5):  # via gymnasium.make, so the checker can build every render mode from the spec
            check_env(gymnasium.make("marl_uav/CoInferenceJoint-v0", overrides=ov, render_mode="rgb_array").unwrapped)
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3.check_env(marl_uav.joint_env(overrides=K3), warn=True)


def test_render_accepts_a_positional_mode() -> None:
    env = marl_uav.parallel_env(overrides=K3, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render("rgb_array")  # the old call RLlib's wrappers make
    assert frame.shape[2] == 3 and frame.dtype == np.uint8
    raw = marl_uav.raw_env(overrides=K3)  # no render_mode: the positional mode renders this frame
    raw.reset(seed=0)
    assert raw.render("rgb_array").shape == frame.shape
    with pytest.raises(ValueError, match="render: expected a mode"):
        raw.render("ansi")


def test_joint_action_layout_and_episode() -> None:
    env = marl_uav.joint_env(overrides=K3)
    k = 3
    assert env.action_space.shape == (1 + 2 * k,)
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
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
                want = [expert_bin(float(x), 4) for x in a[1 + k :]]
                assert np.array_equal(st.ratio_idx_BK[0][sel], np.asarray(want)[sel])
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


def test_action_mask_option_follows_pettingzoos_convention() -> None:
    """action_mask=True: Dict observations (`observation`, and `action_mask` for the Discrete
    experts: all ones when the action is used, only index 0 when it is ignored); both APIs pass."""
    from pettingzoo.test import api_test, parallel_api_test

    api_test(marl_uav.env(overrides=K3, action_mask=True), num_cycles=60)
    parallel_api_test(marl_uav.parallel_env(overrides=K3, action_mask=True), num_cycles=60)
    env = marl_uav.parallel_env(overrides=NS5, action_mask=True)
    w = len(env.scenario.offload.ratios)
    obs, _ = env.reset(seed=0)
    sch = env.world.schedule
    for n in range(2 * sch.n_sync if hasattr(sch, "n_sync") else 10):
        assert set(obs["uav"]) == {"observation"} and set(obs["expert_0"]) == {"observation", "action_mask"}
        want = np.ones(w, np.int8) if sch.is_decision(n) else np.eye(1, w, dtype=np.int8)[0]
        assert np.array_equal(obs["expert_0"]["action_mask"], want), n
        assert all(env.observation_space(a).contains(obs[a]) for a in obs)
        obs, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
    aec = marl_uav.raw_env(overrides=K3, action_mask=True)
    aec.reset(seed=0)
    for agent in aec.agent_iter(40):
        o, _, term, trunc, _ = aec.last()
        if agent.startswith("expert_"):
            assert np.array_equal(o["action_mask"], np.ones(w, np.int8))  # acting: every ratio allowed
        aec.step(None if term or trunc else aec.action_space(agent).sample())
    with pytest.raises(ValueError, match="action_mask=True: .*box_actions=True has none"):
        marl_uav.env(overrides=K3, action_mask=True, box_actions=True)
    with pytest.raises(ValueError, match="due_only=True: the AEC view has no such switch"):
        marl_uav.raw_env(overrides=K3, due_only=True)


def test_the_joint_env_has_its_registered_spec_when_built_directly() -> None:
    env = marl_uav.joint_env(overrides=K3)
    assert env.spec is not None and env.spec.id == "marl_uav/CoInferenceJoint-v0"
    assert env.spec.kwargs == {"overrides": K3}
