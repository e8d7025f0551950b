"""The update paths' steps, one test each: the paper-exact path (`configs/train/paper_update.yaml`)
is the paper's composition, and every step of ours does what its docstring says."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.learned import LearnedHeading, relaxed_top_k_np
from agents.networks import NumpyUAVActor
from agents.team import build_team
from marl_uav.evaluation.metrics import served_distances
from marl_uav.hdrl import paths
from marl_uav.hdrl.paths import (
    PATHS,
    consistent_target_decision,
    extended_critic_input,
    own_top_u_mask,
    paper_target_decision,
    stored_mask,
)
from marl_uav.hdrl.relax import hard_top_k, relaxed_top_k
from marl_uav.hdrl.replay import ReplayBatch
from marl_uav.schema import ConfigError, from_dict
from marl_uav.sim import advance, reset
from marl_uav.sim.core import local_inference_reward
from marl_uav.sim.offload import top_u
from marl_uav.training.build import build_learner
from marl_uav.training.collector import Exploration
from marl_uav.training.config import RunConfig, load_run_config
from marl_uav.training.diagnostics import DiagnosticStates, _row_corr, diagnose

from .conftest import PAPER_UPDATE, TINY_RUN_SCENARIO

EXPL = Exploration(0.5, 0.5, 0.1)


def _cfg(*extra: str, paper: bool = False) -> RunConfig:
    return load_run_config(PAPER_UPDATE if paper else None, [*TINY_RUN_SCENARIO, *extra])


def _batch(cfg: RunConfig, b: int = 3, seed: int = 0) -> ReplayBatch:
    """A replay-shaped mini-batch of real episodes collected by the learner's own actors."""
    from agents.learned import ExplorationNoise
    from marl_uav.sim.rng import stream
    from marl_uav.training.collector import collect_batched

    learner, world = build_learner(cfg)
    batch, _ = collect_batched(
        world,
        build_team(cfg.train.team, learner.policy).frozen(),
        list(range(b)),
        EXPL,
        ExplorationNoise(stream(seed, "t")),
        critic_state=False,
    )
    arrays = {name: torch.from_numpy(a) for name, a in batch.arrays().items()}
    return ReplayBatch(**arrays, fingerprint_B1=torch.full((b, 1), 0.25))


def test_paper_update_preset_is_the_paper_path_and_every_step_is_the_papers() -> None:
    t = _cfg(paper=True).train
    assert (
        t.update.update_path == "paper" and t.update.gating_step is None and t.update.heading_residual_penalty is None
    )
    learner, _ = build_learner(_cfg(paper=True))
    path = learner.ctx.path
    assert (path.relaxation, path.heading_encoding, path.residual_heading, path.bootstrap) == (
        "softmax",
        "angle",
        False,
        "one_step",
    )
    assert (path.target_decision, path.actor_mask, path.fingerprint) == (paper_target_decision, stored_mask, False)
    assert learner.ctx.gating_weight == 0.0 and learner.ctx.residual_penalty == 0.0
    assert learner.policy.uav is not None and not learner.policy.uav.residual
    ours, _ = build_learner(_cfg())
    assert (ours.ctx.gating_weight, ours.ctx.residual_penalty, ours.policy.relaxation) == (1.0, 0.05, "relaxed_topk")


OLD_PAPER = {
    "relaxation": "softmax",
    "consistent_decisions": False,
    "critic_phase": False,
    "critic_reference": False,
    "critic_fingerprint": False,
    "deviation_timing": "slot",
    "critic_target": "one_step",
    "reward_baseline": "none",
    "gating_step": 0.0,
    "heading_encoding": "angle",
    "heading_head": "absolute",
    "heading_residual_penalty": 0.05,
}
"""A paper-path run's saved `train` section before the switches were retired."""
OLD_OURS = {
    "relaxation": "relaxed_topk",
    "consistent_decisions": True,
    "critic_phase": True,
    "critic_reference": True,
    "critic_fingerprint": True,
    "deviation_timing": "next",
    "critic_target": "period",
    "reward_baseline": "local",
    "gating_step": 1.0,
    "heading_encoding": "unit",
    "heading_head": "residual",
    "heading_residual_penalty": 0.05,
}


@pytest.mark.parametrize(("old", "path"), [(OLD_PAPER, "paper"), (OLD_OURS, "ours")])
def test_a_saved_config_with_the_retired_switches_loads_as_its_path(old: dict, path: str, tmp_path: Path) -> None:
    """Old run directories still evaluate and resume: their config is the same RunConfig."""
    import yaml

    from marl_uav.training.config import upgrade_saved_config

    f = tmp_path / "run.yaml"
    f.write_text(yaml.safe_dump({"train": old}))
    today = load_run_config(PAPER_UPDATE if path == "paper" else None)
    assert load_run_config(f) == today
    assert from_dict(RunConfig, upgrade_saved_config({"train": dict(old)}, "saved")) == today
    a_few = {k: old[k] for k in ("critic_target", "relaxation")}  # the rest at their old defaults (ours)
    f.write_text(yaml.safe_dump({"train": a_few}))
    if path == "ours":
        assert load_run_config(f).train.update.update_path == "ours"
    else:
        with pytest.raises(ConfigError, match="is not one update path"):
            load_run_config(f)


def test_the_replay_loads_a_checkpoint_written_before_its_fields_carried_their_shapes() -> None:
    from marl_uav.hdrl.replay import EpisodeReplay, legacy_name

    batch = _batch(_cfg(), b=2)
    old = {legacy_name(name): t for name, t in batch.arrays().items()}
    assert {"obs", "theta", "zom", "fingerprint"} <= set(old)
    replay = EpisodeReplay(4)
    replay.load_state_dict({"ptr": 2, "size": 2, "capacity": 4, "data": old})
    got = replay.get(np.array([0, 1]))
    assert set(got.arrays()) == set(batch.arrays())
    assert all(torch.equal(a, getattr(batch, name)) for name, a in got.arrays().items())


def test_a_mixture_of_the_retired_switches_is_a_one_line_error_naming_them() -> None:
    with pytest.raises(ConfigError, match=r"train\.critic_target=one_step is not one update path") as e:
        load_run_config(None, ["train.critic_target=one_step"])
    assert "\n" not in str(e.value) and "update_path=paper" in str(e.value)
    with pytest.raises(ConfigError, match=r"train\.critic_target=foo is not one update path"):
        load_run_config(None, ["train.critic_target=foo"])  # neither path's value: named, not blank
    with pytest.raises(ConfigError, match="heading_residual_penalty"):
        load_run_config(None, ["train.update_path=paper", "train.heading_residual_penalty=0.1"])


# -- relaxed top-k ------------------------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(k=st.integers(2, 9), data=st.data(), seed=st.integers(0, 2**31 - 1))
def test_relaxed_top_k_sums_to_u_and_its_two_spellings_agree(k: int, data: st.DataObject, seed: int) -> None:
    u = data.draw(st.integers(1, k))
    tau = data.draw(st.sampled_from([0.05, 0.3, 1.0]))
    s = np.random.default_rng(seed).normal(size=(5, k)) * 3
    a = relaxed_top_k_np(s, u, tau)
    b = relaxed_top_k(torch.from_numpy(s), u, tau).numpy()
    np.testing.assert_allclose(a, b, atol=1e-9)
    np.testing.assert_allclose(a.sum(axis=1), u, atol=1e-6)
    assert np.all(a >= 0)  # (an entry may exceed 1 at a large τ: the relaxation is not a k-hot)


def test_relaxed_top_k_tends_to_the_hard_top_u_and_hard_top_k_ties_like_the_sim() -> None:
    s = np.array([[0.3, 2.0, -1.0, 1.5, 0.0], [1.0, 1.0, 1.0, 0.0, 1.0]])
    hard = top_u(s, 2).astype(float)
    np.testing.assert_allclose(relaxed_top_k_np(s[:1], 2, 1e-3), hard[:1], atol=1e-6)
    np.testing.assert_array_equal(hard_top_k(torch.from_numpy(s), 2).numpy(), hard)  # ties: lower index


# -- the steps of our path ---------------------------------------------------------------------------
def test_actor_loss_masks_by_its_own_sample_on_our_path_and_by_the_stored_xi_on_the_papers() -> None:
    torch.manual_seed(0)
    zx, gx = torch.randn(6, 3), torch.randn(6, 3)
    stored = torch.tensor([[1.0, 1.0, 0.0]]).repeat(6, 1)
    cfg = _cfg()
    batch = _batch(cfg, b=2)
    batch = ReplayBatch(**{**batch.arrays(), "xi_BPK": stored.view(2, 3, 3)})
    learner, _ = build_learner(cfg)
    torch.testing.assert_close(stored_mask(learner.ctx, batch, zx, gx), stored)
    own = torch.from_numpy(top_u((zx + gx).numpy(), 2).astype(np.float32))
    torch.testing.assert_close(own_top_u_mask(learner.ctx, batch, zx, gx), own)
    assert PATHS["ours"].actor_mask is own_top_u_mask and PATHS["paper"].actor_mask is stored_mask


def test_target_decides_at_decision_slots_and_holds_the_executed_decision_after() -> None:
    cfg = _cfg()
    learner, world = build_learner(cfg)
    batch = _batch(cfg)
    sch = world.schedule
    js = torch.arange(1, sch.num_slots)
    zx, zo, xi = consistent_target_decision(learner.ctx, batch, learner.nets.target_inference, js, EXPL)
    obs = batch.obs_BND
    tzx, _ = learner.nets.target_inference(obs[:, learner.ctx.index.decision_P].reshape(-1, obs.shape[-1]))
    own = hard_top_k(tzx, 2).view(3, sch.num_periods, -1)
    for col, j in enumerate(js.tolist()):
        p = sch.period_of(j)
        dec = sch.decision_slot(p)
        if dec is None or j < dec:
            assert float(xi[:, col].abs().sum()) == 0.0
        elif j == dec:
            torch.testing.assert_close(xi[:, col], own[:, p])
        else:  # held: the stored decision, relaxed vectors included
            torch.testing.assert_close(xi[:, col], batch.xi_BPK[:, p])
            torch.testing.assert_close(zx[:, col], batch.zxi_BPK[:, p])
    _, _, xi_p = paper_target_decision(learner.ctx, batch, learner.nets.target_inference, js, EXPL)
    torch.testing.assert_close(xi_p, learner.ctx.index.spread(batch.xi_BPK)[:, js])


def test_our_critic_sees_the_phase_of_the_slot_within_its_period_and_the_papers_only_o() -> None:
    cfg = _cfg()
    learner, world = build_learner(cfg)
    batch = _batch(cfg)
    d = batch.obs_BND.shape[-1]
    n_sync = world.cfg.timing.n_sync
    phase = extended_critic_input(learner.ctx, batch, None)[..., d : d + n_sync]
    expected = torch.zeros(world.num_slots, n_sync)
    expected[torch.arange(world.num_slots), torch.arange(world.num_slots) % n_sync] = 1
    torch.testing.assert_close(phase[0], expected)
    paper, _ = build_learner(_cfg(paper=True))
    assert paper.critic_inputs(batch) is batch.obs_BND


def test_period_target_sums_the_periods_rewards_and_bootstraps_at_the_next_period() -> None:
    cfg = _cfg()
    learner, world = build_learner(cfg)
    for p_ in learner.nets.q.target_critics.parameters():  # Q' ≡ 1: y = rewards to the period end + 1
        torch.nn.init.zeros_(p_)
    learner.nets.q.target_critics.nets[0][-1].bias.data.fill_(1.0)
    s = paths.update_inputs(learner.ctx, _batch(cfg), 0.05, 0.25)
    y = paths.targets(learner.ctx, s, learner.nets, EXPL).view(3, -1)
    r = s.r_BN
    sch = world.schedule
    for n in range(world.num_slots):
        end = sch.period_end(sch.period_of(n))
        boot = 1.0 if end + 1 < world.num_slots else 0.0
        torch.testing.assert_close(y[:, n], r[:, n : end + 1].sum(dim=1) + boot)


def test_baseline_and_retimed_deviation_keep_every_episodes_return_up_to_the_local_reward() -> None:
    batch = _batch(_cfg())
    ours, theirs = PATHS["ours"].rewards(batch, 0.05), PATHS["paper"].rewards(batch, 0.05)
    torch.testing.assert_close(ours.sum(dim=1), theirs.sum(dim=1) - batch.r_local_BN.sum(dim=1))


def test_local_inference_reward_is_the_reward_of_a_period_without_offloading(scenario: object) -> None:
    from marl_uav.sim import World

    world = World.build(scenario)
    st_ = reset(world, [4, 5])
    got = []
    while st_.slot < world.num_slots:
        res = advance(world, st_, np.zeros(2))  # no decide: nobody offloads
        if res.period_end:
            got.append((res.reward_inference_B, local_inference_reward(world, st_, world.schedule.period_of(res.slot))))
    assert len(got) == world.schedule.num_periods  # every period ended once: the loop compared something
    for r, b in got:
        np.testing.assert_array_equal(r, b)


def test_gating_step_pulls_toward_the_subset_the_critic_rates_best(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = _cfg()
    learner, world = build_learner(cfg)
    batch = _batch(cfg)
    k = world.num_gds
    value = torch.tensor([0.0, 3.0, 1.0])  # a linear critic: Q(S) = Σ_{k∈S} v_k → best {1, 2}
    monkeypatch.setattr(learner.critics, "score_subsets", lambda obs, head, om, cand, masked: (cand * value).sum(-1))
    zx = torch.zeros(3, learner.ctx.index.num_periods, k, requires_grad=True)
    zo = torch.zeros(3 * learner.ctx.index.num_periods, k, learner.ctx.w)
    loss = paths.gating_loss(
        learner.ctx, paths.update_inputs(learner.ctx, batch, 0.05, 0.25), learner.nets, zx, zo, EXPL
    )
    loss.backward()
    g = zx.grad.reshape(-1, k).mean(dim=0)
    assert g[1] < 0 and g[2] < 0 and g[0] > 0  # descent raises z_1, z_2 and lowers z_0


# -- the residual UAV actor ---------------------------------------------------------------------
def test_untrained_residual_actor_flies_the_duty_and_its_numpy_copy_agrees() -> None:
    cfg = _cfg()
    learner, world = build_learner(cfg)
    uav = learner.policy.uav
    assert uav is not None and uav.residual
    st_ = reset(world, [0, 1])
    heading = LearnedHeading(uav)
    from marl_uav.sim import uav_observation

    while st_.slot < world.num_slots - 1:
        o = uav_observation(world, st_)
        th = heading.heading(world, st_, explore=False)
        base = uav.frame.heading_inputs_np(o)[0]
        assert np.all(np.abs(np.angle(np.exp(1j * (th - base)))) < 0.2)  # within ~11° of the checkpoint
        np.testing.assert_allclose(NumpyUAVActor(uav)(o), th, atol=1e-5)
        advance(world, st_, th)


# -- diagnostics -------------------------------------------------------------------------------
def test_row_correlation() -> None:
    a = np.array([[1.0, 2.0, 3.0], [1.0, 1.0, 1.0], [3.0, 2.0, 1.0]])
    b = np.array([[2.0, 4.0, 6.5], [0.0, 1.0, 2.0], [1.0, 2.0, 3.0]])
    first = np.corrcoef(a[0], b[0])[0, 1]
    assert _row_corr(a, b) == pytest.approx((first - 1.0) / 2)  # the constant row is skipped


def test_diagnostics_agreement_is_one_for_a_gating_that_ranks_by_entropy(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = _cfg()
    learner, world = build_learner(cfg)
    states = DiagnosticStates.build(world, learner, seed=0, episodes=4, critic_state=False)
    d = diagnose(learner, states, EXPL, 0.5)
    assert -1.0 <= d["critic_rank_corr"] <= 1.0 and 0.0 <= d["gating_greedy_agreement"] <= 1.0
    k = world.num_gds
    monkeypatch.setattr(learner.policy, "inference", lambda obs: (obs[:, 3 : 3 + k] * 10, torch.zeros(len(obs), k, 4)))
    assert diagnose(learner, states, EXPL, 0.5)["gating_greedy_agreement"] == 1.0


def test_served_distance_on_the_reference_path_equals_the_reference_distance(scenario: object) -> None:
    from marl_uav.sim import World

    world = World.build(scenario)
    traj = np.repeat(world.ref_xy_N2[None], 2, axis=0)
    att = np.zeros((2, world.schedule.num_periods, world.num_gds), dtype=bool)
    att[0, 1, 0] = att[0, 3, 2] = True
    served, ref = served_distances(world, traj, att)
    assert served[0] == pytest.approx(ref[0]) and math.isnan(served[1])
    slots = list(world.schedule.window_slots(1))
    d = np.linalg.norm(world.ref_xy_N2[slots] - world.gd_xy_K2[0], axis=1).mean()
    slots3 = list(world.schedule.window_slots(3))
    d3 = np.linalg.norm(world.ref_xy_N2[slots3] - world.gd_xy_K2[2], axis=1).mean()
    assert ref[0] == pytest.approx((d + d3) / 2)
