"""The batched TorchRL env (`marl_uav.torchrl_env`): TorchRL's own spec check, parity with the
parallel env episode for episode, masks, strict actions, seeding, and a short IPPO run."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchrl")

import marl_uav  # noqa: E402
from marl_uav.sim.offload import top_u  # noqa: E402

S = ["data.table=synthetic", "data.synthetic_samples=200"]
# unequal sizes (K ≠ U ≠ n_sync) so an axis mix-up shows
SHAPES = [[*S, "gds.count=3", "offload.max_offload=2"], [*S, "gds.count=5", "offload.max_offload=2"]]


pytestmark = pytest.mark.usefixtures("one_thread")


def _random_actions(env, rng: np.random.Generator) -> dict[str, np.ndarray]:
    b, k = env.batch_size[0], env.num_gds
    return {
        "theta": rng.uniform(-math.pi, math.pi, size=(b, 1, 1)).astype(np.float32),
        "scores": rng.uniform(0, 1, size=(b, 1, k)).astype(np.float32),
        "idx": rng.integers(0, env.num_ratios, size=(b, k)),
    }


def _act(env, td, a: dict[str, np.ndarray]):
    td.set(("uav", "action"), torch.from_numpy(a["theta"]))
    td.set(("router", "action"), torch.from_numpy(a["scores"]))
    td.set(("experts", "action"), torch.from_numpy(a["idx"]))
    return env.step(td)


@pytest.mark.parametrize("overrides", SHAPES)
def test_torchrl_check_env_specs(overrides: list[str]) -> None:
    from torchrl.envs.utils import check_env_specs

    env = marl_uav.torchrl_env(overrides=overrides, num_envs=3, seed=0)
    check_env_specs(env)
    assert env.group_map["experts"] == [f"expert_{k}" for k in range(env.num_gds)]


@pytest.mark.parametrize("reward_at_turn", [True, False])
@pytest.mark.parametrize("overrides", SHAPES)
def test_each_batched_episode_is_the_parallel_envs_episode(overrides: list[str], reward_at_turn: bool) -> None:
    """Observation for observation and, for every agent, reward for reward in both reward modes."""
    env = marl_uav.torchrl_env(overrides=overrides, num_envs=3, seed=7, reward_at_turn=reward_at_turn)
    td = env.reset()
    seeds = list(env.episode_seeds)
    par = [marl_uav.parallel_env(overrides=overrides, reward_at_turn=reward_at_turn) for _ in seeds]
    pobs = [p.reset(seed=s)[0] for p, s in zip(par, seeds)]
    rng = np.random.default_rng(0)
    k, u = env.num_gds, env.max_offload
    for _slot in range(env.world.num_slots):
        for b, o in enumerate(pobs):  # observations: the parallel env's without its is_due flag
            np.testing.assert_array_equal(td["uav", "observation"][b, 0].numpy(), o["uav"][1:])
            np.testing.assert_array_equal(td["router", "observation"][b, 0].numpy(), o["router"][1:])
            assert bool(td["router", "mask"][b, 0]) == bool(o["router"][0])
            assert td["experts", "mask"][b].tolist() == [bool(o[f"expert_{i}"][0]) for i in range(k)]
        a = _random_actions(env, rng)
        out = _act(env, td, a)
        nxt = out["next"]
        for b, p in enumerate(par):
            acts = {"uav": a["theta"][b, 0], "router": a["scores"][b, 0]}
            acts.update({f"expert_{i}": int(a["idx"][b, i]) for i in range(k)})
            pobs[b], rew, term, _, _ = p.step(acts)
            got = [nxt["uav", "reward"][b, 0, 0], nxt["router", "reward"][b, 0, 0], *nxt["experts", "reward"][b, :, 0]]
            want = [rew["uav"], rew["router"], *(rew[f"expert_{i}"] for i in range(k))]
            assert [float(x) for x in got] == pytest.approx(want, rel=1e-6, abs=1e-6)
            assert bool(nxt["done"][b, 0]) == term["uav"]
        if bool(td["router", "mask"][0, 0]):  # a decision step: the selection is the scores' top U
            sel = top_u(a["scores"][:, 0, :].astype(np.float64), u)
            assert nxt["experts", "selected"].numpy().tolist() == sel.tolist()
            assert sel.sum(1).tolist() == [u] * env.batch_size[0]
        td = nxt
    assert bool(td["done"].all()) and all(not p.agents for p in par)


def test_every_decision_is_rewarded_at_its_own_step_and_nothing_is_lost() -> None:
    """The default (reward_at_turn): filtered by the masks (experts: mask ∧ selected), the router's
    and the experts' steps carry their return; every agent's rewards add up to the episode return.
    The slot-time mode gives r[n] to everyone, so there the masked steps carry the same as the uav."""
    torch.manual_seed(0)
    env = marl_uav.torchrl_env(overrides=SHAPES[1], num_envs=4, seed=2)
    td = env.rollout(1000, break_when_any_done=True)
    team = td["next", "uav", "reward"][..., 0, 0].double().sum(1)  # (B,): the uav gets r[n] every slot
    router = td["next", "router", "reward"][..., 0, 0]
    router_used = td["router", "mask"][..., 0]
    experts = td["next", "experts", "reward"][..., 0]
    experts_used = td["experts", "mask"] & td["next", "experts", "selected"]
    per_episode = router[router_used].reshape(env.batch_size[0], -1)  # (B, decisions)
    assert bool((per_episode[:, 1:] != 0).all())  # from the second decision on: the period's return
    assert bool((router[~router_used & ~td["next", "done"][..., 0]] == 0).all())  # others' steps: 0
    assert float((experts[experts_used] != 0).double().mean()) >= 0.75
    assert bool((experts[~experts_used & ~td["next", "done"][..., 0].unsqueeze(-1).expand_as(experts_used)] == 0).all())
    for g in env.group_map:
        sums = td["next", g, "reward"][..., 0].double().sum(1)  # (B, n_g)
        assert torch.allclose(sums, team.unsqueeze(-1).expand_as(sums), rtol=1e-5), g
    slot = marl_uav.torchrl_env(overrides=SHAPES[1], num_envs=4, seed=2, reward_at_turn=False)
    torch.manual_seed(0)
    td2 = slot.rollout(1000, break_when_any_done=True)
    assert torch.equal(td2["next", "router", "reward"], td2["next", "uav", "reward"])
    assert torch.equal(td2["next", "uav", "reward"], td["next", "uav", "reward"])  # same episodes, same actions
    with pytest.raises(ValueError, match="reward_at_turn: expected True or False"):
        marl_uav.torchrl_env(overrides=S, reward_at_turn="false")


def test_bad_actions_are_refused_and_change_nothing() -> None:
    env = marl_uav.torchrl_env(overrides=SHAPES[0], num_envs=2, seed=0)
    td = env.reset()
    a = _random_actions(env, np.random.default_rng(1))
    while not bool(td["router", "mask"][0, 0]):  # to the first decision slot: the router is due
        td = _act(env, td, a)["next"]
    n0 = env._st.slot
    for key, bad, msg in [
        ("theta", np.float32(np.nan), r"uav: expected headings .*finite"),
        ("theta", np.float32(4.0), "uav: expected headings"),
        ("scores", np.float32(1.5), "router: expected scores"),
    ]:
        b = {k: v.copy() for k, v in a.items()}
        b[key].flat[0] = bad
        with pytest.raises(ValueError, match=msg):
            _act(env, td.clone(), b)
        assert env._st.slot == n0  # nothing advanced
    b = {k: v.copy() for k, v in a.items()}
    b["scores"][:] = 0.0
    b["scores"][:, :, 0] = 1.0  # GD 0 is selected in every episode
    b["idx"][:, 0] = env.num_ratios
    with pytest.raises(ValueError, match=r"experts: a selected GD's ratio index must be in \[0, "):
        _act(env, td.clone(), b)
    assert env._st.slot == n0 and not env._st.selected_BK.any()
    b["idx"][:, 0] = 0
    b["scores"][:, :, 1] = 0.5  # K = 3, U = 2: GDs 0 and 1 offload, GD 2 does not
    b["idx"][:, 1] = 1
    b["idx"][:, 2] = 99  # an unselected expert's action is ignored, whatever it is
    _act(env, td.clone(), b)
    assert env._st.slot == n0 + 1 and env._st.selected_BK[:, 0].all()
    with pytest.raises(ValueError, match="num_envs: expected a positive integer"):
        marl_uav.torchrl_env(overrides=SHAPES[0], num_envs=0)
    with pytest.raises(ValueError, match="reset together; expected all or none"):
        env.reset(td.empty().set("_reset", torch.tensor([[True], [False]])))
    slot = env._st.slot  # a reset that asks for no episode leaves them running
    kept = env.reset(td.empty().set("_reset", torch.tensor([[False], [False]])))
    assert env._st.slot == slot and not bool(kept["done"].any())


def test_same_seed_same_rollout_other_seed_other_episodes() -> None:
    def rollout(seed: int):
        env = marl_uav.torchrl_env(overrides=SHAPES[0], num_envs=2, seed=seed)
        torch.manual_seed(0)
        return env.rollout(200, break_when_any_done=True), env.episode_seeds

    (a, sa), (b, sb), (c, sc) = rollout(3), rollout(3), rollout(4)
    assert sa == sb and sa != sc
    assert torch.equal(a["next", "uav", "reward"], b["next", "uav", "reward"])
    assert not torch.equal(a["router", "observation"], c["router", "observation"])
    assert a.batch_size[1] == marl_uav.torchrl_env(overrides=SHAPES[0], num_envs=1).world.num_slots


def test_ippo_recipe_trains_every_group_on_its_used_steps() -> None:
    from examples import torchrl_batched_ippo

    env = marl_uav.torchrl_env(overrides=S, num_envs=4)
    n = env.world.num_slots
    out = torchrl_batched_ippo.main(steps=2 * 4 * n, seed=0, overrides=S, num_envs=4)
    trained = out["trained_samples"]
    decisions = int(env.world.schedule.is_decision_N.sum())
    assert trained["uav"] == 2 * 4 * n  # every slot of every episode
    assert trained["router"] == 2 * 4 * decisions  # one sample per period
    assert trained["experts"] == 2 * 4 * decisions * env.max_offload  # only the selected experts
    assert len(out["episode_returns"]) == 2 and all(np.isfinite(out["episode_returns"]))


def test_bench_section_measures_both_envs() -> None:
    from marl_uav.tools import bench

    rows = bench.run(bench.BenchOptions(quick=True), ["torchrl"])
    names = [r.name for r in rows]
    assert any("PettingZooWrapper" in n for n in names) and any("B=1024" in n for n in names)
    assert all(r.value > 0 for r in rows)
