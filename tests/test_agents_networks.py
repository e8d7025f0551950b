"""The HDRL-MoE networks: critic input dimension, Gumbel top-U, grouped experts, numpy snapshots,
and the masked-gradient property (an expert whose GD was never selected gets zero gradient)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.learned import PI32, explore_decision, greedy_decision, to_action_heading
from agents.networks import (
    GroupedExperts,
    MoEInference,
    MonolithicInference,
    NumpyInference,
    NumpyUAVActor,
    UAVActor,
)
from marl_uav.hdrl.critics import Critics, action_dim, assemble_action
from marl_uav.hdrl.replay import ReplayBatch
from marl_uav.sim.observe import ObsLayout
from marl_uav.training.build import build_learner
from marl_uav.training.config import load_run_config

from .conftest import PAPER_UPDATE, TINY_RUN_SCENARIO

TINY = [*TINY_RUN_SCENARIO, "scenario.gds.count=5"]  # K = 5 here: later --set wins


@pytest.mark.parametrize("k,w", [(3, 4), (5, 2), (64, 4)])
def test_action_dim_is_one_plus_k_plus_sum_of_ratios(k: int, w: int) -> None:
    assert action_dim(k, w) == 1 + k + k * w
    a = assemble_action(torch.zeros(7), torch.zeros(7, k), torch.zeros(7, k, w), torch.zeros(7, k), masked=True)
    assert a.shape == (7, 1 + k + k * w)


@pytest.mark.parametrize("paper", [True, False])
@pytest.mark.parametrize("critic_input", ["observation", "state"])
def test_critic_input_has_the_stated_dimension(critic_input: str, paper: bool) -> None:
    cfg = load_run_config(PAPER_UPDATE if paper else None, [*TINY, f"train.critic_input={critic_input}"])
    learner, world = build_learner(cfg)
    layout = ObsLayout.of(world)
    k, w = world.num_gds, len(world.ratios_W)
    obs_dim = layout.obs_dim if critic_input == "observation" else layout.state_dim
    first = learner.critics.nets[0][0]
    if paper:  # o ⊕ [θ, ẑ_ξ, ξ ⊙ ẑ_ω]
        assert first.in_features == obs_dim + 1 + k + k * w == obs_dim + action_dim(k, w)
    else:  # o ⊕ phase (N_sync) ⊕ reference offsets (4) ⊕ fingerprint ⊕ [cos θ, sin θ, ẑ_ξ, ξ ⊙ ẑ_ω]
        extra = world.cfg.timing.n_sync + 4 + 1
        assert first.in_features == obs_dim + extra + 2 + k + k * w == obs_dim + extra + action_dim(k, w, 2)


def test_decentralised_critics_see_only_their_group() -> None:
    c = Critics(6, 16, 3, 4, decentralised=True)
    assert c.names == ("uav", "router", "experts")
    assert [net[0].in_features for net in c.nets] == [6 + 1, 6 + 3, 6 + 12]
    assert c(torch.zeros(2, 6), torch.zeros(2, action_dim(3, 4))).shape == (3, 2)


@settings(max_examples=60, deadline=None)
@given(k=st.integers(1, 9), data=st.data(), seed=st.integers(0, 2**31 - 1))
def test_gumbel_top_u_picks_exactly_u_distinct_gds(k: int, data: st.DataObject, seed: int) -> None:
    u = data.draw(st.integers(1, k))
    w = data.draw(st.integers(2, 5))
    rng = np.random.default_rng(seed)
    b = 16
    zxi = rng.normal(size=(b, k)).astype(np.float32) * 3
    zom = rng.normal(size=(b, k, w)).astype(np.float32)
    # Tiny temperatures (κ^5000·0.5 ≈ 6e-12) must not turn the ranking into ties.
    for tau in (0.5, 6e-12):
        d = explore_decision(
            zxi, zom, rng.gumbel(size=(b, k)), rng.gumbel(size=(b, k, w)), tau_xi=tau, tau_omega=tau, max_offload=u
        )
        assert np.all(d.selected_BK.sum(axis=1) == u)
        assert d.ratio_idx_BK.shape == (b, k)
        assert np.all(d.ratio_idx_BK[~d.selected_BK] == 0)
        assert np.all((d.ratio_idx_BK >= 0) & (d.ratio_idx_BK < w))
        np.testing.assert_allclose(d.zxi_BK.sum(axis=1), 1.0, rtol=1e-6)
        assert np.all(np.isfinite(d.zom_BKW))
    sel, idx = greedy_decision(zxi, zom, u)
    assert np.all(sel.sum(axis=1) == u)


def test_heading_action_is_clipped_into_the_env_space() -> None:
    th = to_action_heading(np.array([-10.0, -np.pi, 0.3, np.pi, 10.0]))
    assert th.min() >= -PI32 and th.max() <= PI32
    assert th[2] == np.float32(0.3)


def test_grouped_experts_equal_k_separate_networks() -> None:
    torch.manual_seed(0)
    g = GroupedExperts(6, 8, 3, 4)
    x = torch.randn(5, 6)
    out = g(x)
    for k in range(3):
        h = torch.relu(x @ g.l1.weight[k] + g.l1.bias[k])
        h = torch.relu(h @ g.l2.weight[k] + g.l2.bias[k])
        torch.testing.assert_close(out[:, k], h @ g.l3.weight[k] + g.l3.bias[k])


@pytest.mark.parametrize("cls", [MoEInference, MonolithicInference])
def test_numpy_snapshot_matches_torch(cls: type) -> None:
    torch.manual_seed(1)
    net = cls(7, 16, 3, 4)
    x = np.random.default_rng(0).normal(size=(9, 7)).astype(np.float32)
    zx, zo = net(torch.from_numpy(x))
    nx, no = NumpyInference(net)(x)
    np.testing.assert_allclose(nx, zx.detach().numpy(), atol=1e-5)
    np.testing.assert_allclose(no, zo.detach().numpy(), atol=1e-5)
    uav = UAVActor(13, 16)
    y = np.random.default_rng(1).normal(size=(9, 13)).astype(np.float32)
    np.testing.assert_allclose(NumpyUAVActor(uav)(y), uav(torch.from_numpy(y)).detach().numpy(), atol=1e-5)


def _batch(learner, world, rng: np.random.Generator, b: int = 6) -> ReplayBatch:  # type: ignore[no-untyped-def]
    layout = ObsLayout.of(world)
    n, p, k, w = world.num_slots, world.schedule.num_periods, world.num_gds, len(world.ratios_W)
    f = np.float32
    xi = np.zeros((b, p, k), f)
    for i in range(b):
        for j in range(p):
            xi[i, j, rng.choice([0, 1, 3], size=2, replace=False)] = 1.0  # GDs 2 and 4: never selected
    zom = rng.dirichlet(np.ones(w), size=(b, p, k)).astype(f)
    zxi = rng.dirichlet(np.ones(k), size=(b, p)).astype(f)
    data = {
        "obs_BND": rng.uniform(size=(b, n, layout.obs_dim)).astype(f),
        "uav_obs_BNU": rng.uniform(size=(b, n, layout.uav_dim)).astype(f),
        "theta_BN": rng.uniform(-3, 3, size=(b, n)).astype(f),
        "r_inf_BN": -rng.uniform(size=(b, n)).astype(f),
        "r_local_BN": -rng.uniform(size=(b, n)).astype(f),
        "dev_km2_BN": rng.uniform(size=(b, n)).astype(f),
        "zxi_BPK": zxi,
        "zom_BPKW": zom,
        "xi_BPK": xi,
        "fingerprint_B1": rng.uniform(size=(b, 1)).astype(f),
    }
    return ReplayBatch(**{key: torch.from_numpy(v) for key, v in data.items()})


def test_masked_gradients_reach_only_selected_experts() -> None:
    """With the paper's mask (the stored ξ) an expert never selected in the batch gets exactly
    zero gradient. (On our path the mask is each fresh sample's own top-U, so the property
    holds per sample: tests/test_train_update.py pins that mask.)"""
    from marl_uav.training.collector import Exploration

    cfg = load_run_config(PAPER_UPDATE, TINY)
    learner, world = build_learner(cfg)
    batch = _batch(learner, world, np.random.default_rng(0))
    learner.update(batch, 0.05, Exploration(0.5, 0.5, 0.1))
    experts = learner.policy.inference.experts  # type: ignore[union-attr]
    for layer in (experts.l1, experts.l2, experts.l3):
        g_w, g_b = layer.weight.grad, layer.bias.grad
        assert g_w is not None and g_b is not None
        for k in (2, 4):  # never selected in the batch: exactly zero gradient
            assert torch.count_nonzero(g_w[k]) == 0 and torch.count_nonzero(g_b[k]) == 0
        for k in (0, 1, 3):
            assert torch.count_nonzero(g_w[k]) > 0
    gating = learner.policy.inference.gating[0].weight.grad  # type: ignore[union-attr,index]
    assert gating is not None and torch.count_nonzero(gating) > 0


@pytest.mark.parametrize(
    ("team", "frozen", "learning"),
    [
        ("train.team.router=greedy_entropy", "gating", "experts"),
        ("train.team.experts=max_feasible", "experts", "gating"),
    ],
)
def test_a_heuristic_half_of_the_moe_gets_no_gradient(team: str, frozen: str, learning: str) -> None:
    """Heuristic router + learned experts: the critic sees the stored one-hots of the heuristic's
    selection, the experts learn masked by it, the gating gets no gradient (and vice versa)."""
    from marl_uav.training.collector import Exploration

    learner, world = build_learner(load_run_config(None, [*TINY, team]))
    assert isinstance(learner.policy.inference, MoEInference)
    learner.update(_batch(learner, world, np.random.default_rng(0)), 0.05, Exploration(0.5, 0.5, 0.1))
    assert all(p.grad is None for p in getattr(learner.policy.inference, frozen).parameters())
    grads = [p.grad for p in getattr(learner.policy.inference, learning).parameters()]
    assert all(g is not None for g in grads) and any(torch.count_nonzero(g) > 0 for g in grads if g is not None)


def test_monolithic_network_is_not_masked() -> None:
    from marl_uav.training.collector import Exploration

    cfg = load_run_config(None, [*TINY, "train.team.inference_net=monolithic"])
    learner, world = build_learner(cfg)
    assert isinstance(learner.policy.inference, MonolithicInference) and not learner.ctx.masked
    batch = _batch(learner, world, np.random.default_rng(0))
    learner.update(batch, 0.05, Exploration(0.5, 0.5, 0.1))
    k, w = world.num_gds, len(world.ratios_W)
    out_w = learner.policy.inference.net[-1].weight.grad  # (K + K·W, hidden)
    assert out_w is not None
    ratio_rows = out_w[k:].reshape(k, w, -1)
    assert all(torch.count_nonzero(ratio_rows[j]) > 0 for j in range(k))  # every GD's ratio logits learn


@pytest.mark.parametrize("decentralised", [False, True])
@pytest.mark.parametrize("masked", [True, False])
def test_factorised_subset_scores_equal_the_critic_on_assembled_actions(decentralised: bool, masked: bool) -> None:
    torch.manual_seed(0)
    k, w, o, d, c = 5, 4, 7, 6, 3
    critics = Critics(o, 16, k, w, decentralised=decentralised, heading_dim=2)
    obs, head, om = torch.randn(d, o), torch.randn(d, 2), torch.rand(d, k, w)
    cand = (torch.rand(c, d, k) > 0.5).float()
    a = assemble_action(
        head.repeat(c, 1), cand.reshape(c * d, k), om.repeat(c, 1, 1), cand.reshape(c * d, k), masked=masked
    )
    with torch.no_grad():
        expected = critics(obs.repeat(c, 1), a).sum(0).view(c, d)
        got = critics.score_subsets(obs, head, om, cand, masked=masked)
    torch.testing.assert_close(got, expected)
