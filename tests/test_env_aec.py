"""The AEC env: PettingZoo's compliance harness on several unequal shapes, turn order, reward
bookkeeping, infos, observations, registration and introspection."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

import marl_uav
from marl_uav.config import load_scenario
from marl_uav.envs.episode import INFO_KEYS
from marl_uav.schema import ConfigError
from marl_uav.sim.offload import top_u

BASE = ["data.table=synthetic", "data.synthetic_samples=200"]
# unequal sizes everywhere (K ≠ U ≠ N_sync), so axis and index mistakes show
SHAPES = {
    "K3_U2": ["gds.count=3", "offload.max_offload=2"],
    "K5_U1": ["gds.count=5", "offload.max_offload=1"],
    "Nsync5_Nlocal2": ["timing.n_sync=5", "timing.n_local=2"],
    "K16_U8": ["gds.count=16", "offload.max_offload=8"],
}


def overrides(shape: str) -> list[str]:
    return [*BASE, *SHAPES[shape]]


@pytest.fixture(autouse=True)
def _quiet() -> None:
    # the harness warns about naming/heterogeneous spaces, which this env has by design
    warnings.filterwarnings("ignore", module="pettingzoo")


@pytest.mark.parametrize("shape", SHAPES)
def test_pettingzoo_harness(shape: str, monkeypatch: pytest.MonkeyPatch) -> None:
    from pettingzoo.test import api_test, render_test, seed_test, state_test

    ov = overrides(shape)
    api_test(marl_uav.env(overrides=ov), num_cycles=200)
    seed_test(lambda: marl_uav.env(overrides=ov), num_cycles=200)
    state_test(marl_uav.env(overrides=ov), marl_uav.parallel_env(overrides=ov))
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # human mode opens a (dummy) pygame window
    render_test(lambda render_mode=None: marl_uav.env(overrides=ov, render_mode=render_mode))


def play(env, rng: np.random.Generator) -> list[tuple[str, int, float]]:
    """Random episode; returns (agent, slot, reward from last()) per turn."""
    log = []
    for agent in env.agent_iter():
        _, reward, term, trunc, _ = env.last()
        log.append((agent, env.unwrapped.sim_state.slot, float(reward)))
        env.step(None if (term or trunc) else env.action_space(agent).sample())
    return log


@pytest.mark.parametrize("shape", ["K5_U1", "Nsync5_Nlocal2"])
def test_turn_order_follows_the_schedule(shape: str) -> None:
    raw = marl_uav.raw_env(overrides=overrides(shape))
    raw.reset(seed=3)
    sch = raw.world.schedule
    turns: dict[int, list[str]] = {}
    selected: dict[int, np.ndarray] = {}
    while not raw.terminations["uav"]:
        n = raw.sim_state.slot
        agent = raw.agent_selection
        turns.setdefault(n, []).append(agent)
        action = raw.action_space(agent).sample()
        if agent == "router":
            selected[n] = top_u(np.asarray(action, dtype=np.float64)[None], raw.scenario.offload.max_offload)[0]
        raw.step(action)
    for n in range(raw.world.num_slots):
        expected = sch.turn_order(n, selected.get(n))
        assert turns[n] == expected, (n, turns[n], expected)
        assert (n in selected) == sch.is_decision(n)
    # then every agent steps None once, in possible_agents order
    dead = []
    while raw.agents:
        dead.append(raw.agent_selection)
        raw.step(None)
    assert dead == raw.possible_agents


@pytest.mark.parametrize("reward_at_turn", [True, False])
def test_every_slot_gives_every_agent_a_turn_and_plays_the_native_episode(reward_at_turn: bool) -> None:
    """every_slot=True: every agent takes a turn each slot (router, experts, uav), the turns that
    are not due are ignored (any action, nothing earned, is_due False); under the same used actions
    the episode is the native env's, slot for slot, and each agent's rewards add up to the same."""
    ov = overrides("K3_U2")
    runs = []
    for every_slot in (False, True):
        env = marl_uav.env(overrides=ov, reward_at_turn=reward_at_turn, every_slot=every_slot)
        env.reset(seed=5)
        acted: list[tuple[str, int]] = []
        earned = dict.fromkeys(env.possible_agents, 0.0)
        ignored = 0
        for agent in env.agent_iter():
            _, _, term, trunc, info = env.last()
            if term or trunc:
                env.step(None)
            elif not info["is_due"]:  # only with every_slot: an ignored turn, any value
                assert every_slot and agent != "uav"
                env.step("not read")
                assert env.rewards[agent] == 0.0
                ignored += 1
            else:
                acted.append((agent, env.unwrapped.sim_state.slot))
                space = env.action_space(agent)
                env.step(space.sample())  # each space seeded by reset(seed=5): the same draws in both
            for a, r in env.rewards.items():
                earned[a] += r
        runs.append((acted, env.unwrapped.sim_state.traj_BN2.copy(), earned, ignored))
    (acted_n, traj_n, earned_n, ignored_n), (acted_e, traj_e, earned_e, ignored_e) = runs
    assert acted_n == acted_e  # the same decisions at the same slots, in the same order
    np.testing.assert_array_equal(traj_n, traj_e)
    assert earned_e == pytest.approx(earned_n, rel=1e-12)
    assert ignored_n == 0 and ignored_e > 0


def test_rewards_reach_everyone_and_sum_to_the_return() -> None:
    env = marl_uav.env(overrides=overrides("K3_U2"), reward_at_turn=False)
    env.reset(seed=5)
    team: list[float] = []
    got: dict[str, float] = {a: 0.0 for a in env.possible_agents}
    for agent in env.agent_iter():
        _, reward, term, _, info = env.last()
        got[agent] += reward
        if term:
            env.step(None)
            continue
        slot = env.unwrapped.sim_state.slot
        env.step(env.action_space(agent).sample())
        if env.unwrapped.sim_state.slot != slot:  # the world advanced: team reward to all
            rs = set(env.unwrapped.rewards.values())
            assert len(rs) == 1
            team.append(rs.pop())
        else:
            assert all(r == 0.0 for r in env.unwrapped.rewards.values())
    assert len(team) == env.unwrapped.world.num_slots
    # each agent's rewards from last() over the episode add up to the episode return
    for a, total in got.items():
        assert total == pytest.approx(sum(team), rel=1e-12, abs=1e-12), a
    assert sum(team) < 0


def test_router_reward_is_summed_since_its_last_turn() -> None:
    raw = marl_uav.raw_env(overrides=overrides("Nsync5_Nlocal2"), reward_at_turn=False)
    raw.reset(seed=1)
    slot_reward: list[float] = []
    router_turns: list[tuple[int, float]] = []
    while not raw.terminations["uav"]:
        a = raw.agent_selection
        _, r, *_ = raw.last()
        if a == "router":
            router_turns.append((raw.sim_state.slot, r))
        raw.step(raw.action_space(a).sample())
        if a == "uav":
            slot_reward.append(raw.rewards["uav"])
    (s0, r0), (s1, r1) = router_turns[0], router_turns[1]
    assert r0 == pytest.approx(sum(slot_reward[:s0]))
    assert r1 == pytest.approx(sum(slot_reward[s0:s1]))
    assert raw.infos["router"]["slots_since_last_turn"] == raw.world.num_slots - router_turns[-1][0]


@pytest.mark.parametrize("shape", ["K5_U1", "Nsync5_Nlocal2"])
def test_is_due_and_return_since_last_turn_infos(shape: str) -> None:
    env = marl_uav.env(overrides=overrides(shape), reward_at_turn=False)
    env.reset(seed=6)
    for agent in env.agent_iter():
        _, reward, term, _, info = env.last()
        infos = env.unwrapped.infos
        # return_since_last_turn is, for every agent at every step, what last() gives it at its turn
        for a in env.agents:
            assert infos[a]["return_since_last_turn"] == env.unwrapped._cumulative_rewards[a], a
        assert info["return_since_last_turn"] == reward
        if term:
            assert not any(infos[a]["is_due"] for a in env.agents)
            env.step(None)
            continue
        assert info["is_due"], agent  # the acting agent is due
        queue = env.unwrapped._queue[env.unwrapped._qi :]
        assert {a for a in env.agents if infos[a]["is_due"]} == {"uav", *queue}
        env.step(env.action_space(agent).sample())


@pytest.mark.parametrize("box", [False, True])
def test_reward_at_turn_delivers_each_agents_return_in_its_own_step(box: bool) -> None:
    """reward_at_turn=True (the default): the reward an agent gets in the step of its own action is
    what last() gives it at that turn with reward_at_turn=False; api_test holds; nothing is lost."""
    from pettingzoo.test import api_test

    ov = overrides("Nsync5_Nlocal2")
    api_test(marl_uav.env(overrides=ov, reward_at_turn=False, box_actions=box), num_cycles=300)
    std = marl_uav.env(overrides=ov, reward_at_turn=False, box_actions=box)
    rat = marl_uav.env(overrides=ov, box_actions=box)
    std.reset(seed=3)
    rat.reset(seed=3)
    total = dict.fromkeys(std.possible_agents, 0.0)
    team = 0.0
    for agent in std.agent_iter():
        assert rat.agent_selection == agent
        _, r_std, term, _, _ = std.last()
        if term:
            std.step(None)
            rat.step(None)
            continue
        action = std.action_space(agent).sample()
        std.step(action)
        rat.step(action)
        # the uav's own step advances the world: it gets r[n] at once, in both modes; the router and
        # the experts get, in their own step, the return last() shows them at that turn
        want = std.unwrapped.rewards["uav"] if agent == "uav" else r_std
        assert rat.unwrapped.rewards[agent] == pytest.approx(want, rel=1e-12, abs=1e-15), agent
        if agent == "uav":
            team += std.unwrapped.rewards["uav"]
        for a, r in rat.unwrapped.rewards.items():
            total[a] += r
    for a, t in total.items():
        assert t == pytest.approx(team, rel=1e-12, abs=1e-12), a


def test_infos_have_fixed_keys_shapes_and_dtypes() -> None:
    env = marl_uav.env(overrides=overrides("K5_U1"))
    env.reset(seed=2)
    k = 5
    seen_end = False
    for agent in env.agent_iter():
        _, _, term, _, info = env.last()
        for a in env.agents:
            inf = env.unwrapped.infos[a]
            assert tuple(inf) == INFO_KEYS
            assert np.shape(inf["uav_xy"]) == (2,) and np.shape(inf["rate_bps"]) == (k,)
            for key in ("offloaded", "upload_ok", "correct"):
                assert inf[key].shape == (k,) and inf[key].dtype == bool
            for key in ("slot", "slots_since_last_turn"):
                assert isinstance(inf[key], int)
            for key in ("deviation_sq", "reward_inference", "reward_deviation", "return_since_last_turn"):
                assert isinstance(inf[key], float)
            assert isinstance(inf["is_due"], bool)
        if info["slot"] >= 0 and env.unwrapped.world.schedule.is_period_end_N[info["slot"]]:
            seen_end = True
            assert info["reward_inference"] < 0
        elif info["slot"] >= 0:
            assert not info["offloaded"].any() and info["reward_inference"] == 0.0
        env.step(None if term else env.action_space(agent).sample())
    assert seen_end


def test_info_describes_the_slot_just_played() -> None:
    raw = marl_uav.raw_env(overrides=overrides("K3_U2"))
    raw.reset(seed=4)
    assert raw.infos["uav"]["slot"] == -1
    raw.step(np.array([0.5], dtype=np.float32))
    info = raw.infos["uav"]
    assert info["slot"] == 0 and np.array_equal(info["uav_xy"], raw.scenario.flight.start)
    dev = info["uav_xy"] - raw.reference_xy[0]
    assert info["deviation_sq"] == pytest.approx(float(dev @ dev))
    assert info["reward_deviation"] == pytest.approx(-raw.scenario.reward.deviation_weight * info["deviation_sq"] / 1e6)


def test_observations_valid_for_every_agent_at_every_step() -> None:
    raw = marl_uav.raw_env(overrides=overrides("K3_U2"))
    raw.reset(seed=0)
    while raw.agents:
        for a in raw.possible_agents:
            o = raw.observe(a)
            assert raw.observation_space(a).contains(o), a
        assert raw.state_space.contains(raw.state())
        a = raw.agent_selection
        raw.step(None if raw.terminations[a] else raw.action_space(a).sample())
    o = raw.observe("router")
    assert o[0] == 1.0  # n/N after the mission


def test_uav_sees_the_periods_decision_in_its_own_turn() -> None:
    raw = marl_uav.raw_env(overrides=overrides("K5_U1"))
    raw.reset(seed=0)
    k = 5
    while raw.agent_selection != "router":
        raw.step(np.zeros(1, dtype=np.float32))
    d = raw.observation_space("router").shape[0]
    raw.step(np.array([0.1, 0.9, 0.2, 0.3, 0.4], dtype=np.float32))  # GD1 selected (U = 1)
    assert raw.agent_selection == "expert_1"
    raw.step(3)
    assert raw.agent_selection == "uav"
    o = raw.observe("uav")
    assert np.array_equal(o[d : d + k], [0, 1, 0, 0, 0])
    assert np.allclose(o[d + k :], [0, raw.scenario.offload.ratios[3], 0, 0, 0])


@pytest.mark.parametrize("how", ["config", "option"])
def test_observe_entropy_false_zeroes_entropies(how: str) -> None:
    on = marl_uav.raw_env(overrides=overrides("K3_U2"))
    if how == "config":
        off = marl_uav.raw_env(overrides=[*overrides("K3_U2"), "observation.observe_entropy=false"])
    else:
        off = marl_uav.raw_env(overrides=overrides("K3_U2"), observe_entropy=False)
    assert off.scenario.observation.observe_entropy is False
    on.reset(seed=0)
    off.reset(seed=0)
    assert np.any(on.observe("router")[3:6] > 0)
    assert np.all(off.observe("router")[3:6] == 0)
    assert np.array_equal(on.observe("router")[:3], off.observe("router")[:3])
    assert np.all(
        marl_uav.parallel_env(overrides=overrides("K3_U2"), observe_entropy=False).reset(seed=0)[0]["router"][4:7] == 0
    )  # the parallel view's index 0 is is_due


def test_introspection() -> None:
    raw = marl_uav.raw_env(overrides=overrides("K5_U1"))
    raw.reset(seed=0)
    assert raw.scenario.num_gds == 5
    assert raw.gd_xy.shape == (5, 2) and raw.reference_xy.shape == (raw.scenario.flight.num_slots, 2)
    assert np.array_equal(raw.reference_xy[0], raw.scenario.flight.start)
    assert raw.episode_seed == 0
    assert raw.metadata["is_parallelizable"] is False
    assert raw.metadata["render_modes"] == ["human", "rgb_array"]


def test_same_seed_same_episode_and_unseeded_resets_continue_the_sequence() -> None:
    def episode(env, seed):
        env.reset(seed=seed)
        return [(a, r) for a, _, r in play(env, np.random.default_rng(0))]

    a, b = marl_uav.env(overrides=overrides("K3_U2")), marl_uav.env(overrides=overrides("K3_U2"))
    assert episode(a, 7) == episode(b, 7)
    a.reset(seed=7)
    b.reset(seed=7)
    a.reset()
    b.reset()
    assert a.unwrapped.episode_seed == b.unwrapped.episode_seed != 7


def test_scenario_object_and_config_path(tmp_path) -> None:
    cfg = load_scenario(None, overrides("K3_U2"))
    assert marl_uav.raw_env(cfg).scenario is cfg
    raw = marl_uav.raw_env(config_path="configs/scenario/k8_patrol.yaml", overrides=BASE)
    assert raw.scenario.num_gds == 8 and raw.scenario.path.kind == "waypoints"
    with pytest.raises(ValueError, match="either scenario or config_path"):
        marl_uav.raw_env(cfg, overrides=["gds.count=3"])


def test_bad_config_surfaces_with_the_field_name() -> None:
    with pytest.raises(ConfigError, match="offload.max_offload"):
        marl_uav.raw_env(overrides=[*BASE, "offload.max_offload=9"])
    with pytest.raises(ConfigError, match="timing.n_local"):
        marl_uav.raw_env(overrides=[*BASE, "timing.n_local=4"])
    with pytest.raises(ConfigError, match="nonsense"):
        marl_uav.raw_env(overrides=[*BASE, "flight.nonsense=1"])
    with pytest.raises(ValueError, match="render_mode"):
        marl_uav.raw_env(overrides=BASE, render_mode="ansi")


def test_registered_ids() -> None:
    import gymnasium
    import pettingzoo

    import marl_uav.envs as envs
    from marl_uav.envs.coinference import CoInferenceEnv
    from marl_uav.envs.joint import CoInferenceJointEnv
    from marl_uav.envs.parallel import CoInferenceParallelEnv

    e = pettingzoo.make("aec", "marl_uav/CoInference-v0", overrides=overrides("K3_U2"))
    assert isinstance(e.unwrapped, CoInferenceEnv)
    p = pettingzoo.make("parallel", "marl_uav/CoInference-v0", overrides=overrides("K3_U2"))
    assert isinstance(p, CoInferenceParallelEnv)
    j = gymnasium.make("marl_uav/CoInferenceJoint-v0", overrides=overrides("K3_U2"))
    assert isinstance(j.unwrapped, CoInferenceJointEnv)
    assert isinstance(envs.make(envs.AEC_ID, overrides=overrides("K3_U2")).unwrapped, CoInferenceEnv)


def test_import_marl_uav_registers_the_ids_and_stays_light() -> None:
    code = (
        "import sys, marl_uav; bad = [m for m in ('torch', 'matplotlib', 'marl_uav.sim') if m in sys.modules]; "
        "assert not bad, bad; import gymnasium, pettingzoo; "
        "assert 'marl_uav/CoInference-v0' in pettingzoo.aec_registry; "
        "assert 'marl_uav/CoInference-v0' in pettingzoo.parallel_registry; "
        "assert 'marl_uav/CoInferenceJoint-v0' in gymnasium.registry; "
        "e = pettingzoo.make('parallel', 'marl_uav/CoInference-v0', overrides=['data.table=synthetic']); "
        "assert e.possible_agents[0] == 'uav'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_render_with_a_mode_on_the_default_env() -> None:
    """`marl_uav.env()` (PettingZoo's order-enforcing wrapper) takes `render(mode)`, the positional
    call RLlib's wrappers make, after PettingZoo's reset check; `render()` keeps render_mode's."""
    env = marl_uav.env(overrides=BASE)
    with pytest.raises(AssertionError, match="reset"):
        env.render("rgb_array")
    env.reset(seed=0)
    frame = env.render("rgb_array")
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert env.render() is None
    with pytest.raises(ValueError, match=r"render: expected a mode in \['human', 'rgb_array'\]"):
        env.render("ansi")
    shown = marl_uav.env(overrides=BASE, render_mode="rgb_array")
    shown.reset(seed=0)
    np.testing.assert_array_equal(shown.render(), frame)


def test_max_cycles_truncates_every_view_after_that_many_slots() -> None:
    """max_cycles = slots (the world's cycle): every agent truncated there, not terminated.
    PettingZoo's max_cycles_test passes on the package as called (`max_cycles_test(marl_uav)`): it
    counts a cycle as every agent's turn, so with max_cycles the AEC env gives every agent a turn
    each slot (`every_slot`, the default then); `every_slot=False` keeps the native order, where
    the uav's turns are the cycles. The parallel view's AEC conversion passes too."""
    import types

    import pettingzoo
    from pettingzoo.test import max_cycles_test
    from pettingzoo.utils import parallel_to_aec

    max_cycles_test(marl_uav)  # the natural call: marl_uav.env(max_cycles=4), marl_uav.parallel_env(max_cycles=4)
    ov = overrides("K3_U2")
    for make_aec in (
        lambda **kw: marl_uav.env(overrides=ov, **kw),
        lambda **kw: parallel_to_aec(marl_uav.parallel_env(overrides=ov, **kw)),
    ):
        max_cycles_test(
            types.SimpleNamespace(parallel_env=lambda **kw: marl_uav.parallel_env(overrides=ov, **kw), env=make_aec)
        )
    assert marl_uav.env(overrides=ov, max_cycles=4).unwrapped.every_slot
    assert not marl_uav.env(overrides=ov).unwrapped.every_slot
    assert not marl_uav.env(overrides=ov, max_cycles=4, every_slot=False).unwrapped.every_slot
    with pytest.raises(ValueError, match="every_slot=True: the parallel view has no such switch"):
        marl_uav.parallel_env(overrides=ov, every_slot=True)
    with pytest.raises(ValueError, match="every_slot: expected True or False, got 'yes'"):
        marl_uav.env(overrides=ov, every_slot="yes")
    for every_slot in (False, True):
        aec = pettingzoo.make("aec", "marl_uav/CoInference-v0", max_cycles=4, overrides=ov, every_slot=every_slot)
        aec.reset(seed=0)
        turns = dict.fromkeys(aec.possible_agents, 0)
        for agent in aec.agent_iter():
            _, _, term, trunc, _ = aec.last()
            if term or trunc:
                assert trunc and not term, agent
                aec.step(None)
                continue
            turns[agent] += 1
            aec.step(aec.action_space(agent).sample())
        assert turns["uav"] == 4 and aec.unwrapped.sim_state.slot == 4
        decisions = int(aec.unwrapped.world.schedule.is_decision_N[:4].sum())
        assert turns["router"] == (4 if every_slot else decisions), turns
    joint = marl_uav.joint_env(overrides=ov, max_cycles=2)
    joint.reset(seed=0)
    assert joint.step(joint.action_space.sample())[2:4] == (False, False)
    assert joint.step(joint.action_space.sample())[2:4] == (False, True)
    with pytest.raises(ValueError, match="mission is over"):
        joint.step(joint.action_space.sample())
    # longer than the mission: terminated at N as without it
    n = marl_uav.raw_env(overrides=ov).scenario.flight.num_slots
    par = marl_uav.parallel_env(overrides=ov, max_cycles=n + 5)
    par.reset(seed=0)
    for _ in range(n):
        _, _, term, trunc, _ = par.step({a: par.action_space(a).sample() for a in par.agents})
    assert all(term.values()) and not any(trunc.values()) and par.agents == []
    for bad in (0, -1, 2.5, True, "4"):
        with pytest.raises(ValueError, match=r"max_cycles: expected a positive integer"):
            marl_uav.raw_env(overrides=ov, max_cycles=bad)
