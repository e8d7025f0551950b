"""The GD-equivariant inference actor (`train.actor_arch = equivariant`, issue 21 item 2): its
outputs permute with the GDs, one set of weights runs at any K, GD k's outputs depend only on
the context and GD k's own columns, and it trains deterministically."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from agents.equivariant import CONTEXT_COLS, MASKED_LOGIT, EquivariantMoE, gd_feature_width, per_gd_observation
from agents.networks import NumpyInference
from marl_uav.schema import ConfigError
from marl_uav.training.build import build_learner
from marl_uav.training.config import load_run_config
from marl_uav.training.trainer import train

from .conftest import TINY_RUN_SCENARIO, TINY_SHORT

EQ = ["train.actor_arch=equivariant", "scenario.observation.extra_features=true"]


def _obs(b: int, k: int, extra: bool, seed: int = 0) -> torch.Tensor:
    return torch.rand(b, 3 + (4 * k if extra else k), generator=torch.Generator().manual_seed(seed))


def _permute_obs(obs: torch.Tensor, k: int, perm: torch.Tensor) -> torch.Tensor:
    """o[n] with the GDs reordered: t, rates and (Δx, Δy) pairs alike."""
    parts = [obs[:, :3], obs[:, 3 : 3 + k][:, perm]]
    if obs.shape[1] == 3 + 4 * k:
        parts.append(obs[:, 3 + k : 3 + 2 * k][:, perm])
        parts.append(obs[:, 3 + 2 * k :].reshape(-1, k, 2)[:, perm].reshape(-1, 2 * k))
    return torch.cat(parts, dim=1)


@pytest.mark.parametrize("extra", [False, True])
def test_outputs_permute_with_the_gds(extra: bool) -> None:
    k, w = 6, 4
    torch.manual_seed(0)
    net = EquivariantMoE(3 + (4 * k if extra else k), 16, k, w, 8)
    obs = _obs(5, k, extra)
    perm = torch.tensor([4, 2, 0, 5, 1, 3])
    zx, zo = net(obs)
    zx_p, zo_p = net(_permute_obs(obs, k, perm))
    assert zx.shape == (5, k) and zo.shape == (5, k, w)
    torch.testing.assert_close(zx_p, zx[:, perm])
    torch.testing.assert_close(zo_p, zo[:, perm])


def test_per_gd_observation_reads_the_observation_layout() -> None:
    k = 3
    obs = torch.arange(3 + 4 * k, dtype=torch.float32).unsqueeze(0)
    ctx, gd = per_gd_observation(obs, k)
    assert ctx.tolist() == [[0.0, 1.0, 2.0]]
    # GD 1: t at column 4, rate at 3 + k + 1 = 7, (Δx, Δy) at 3 + 2k + 2 = 11, 12
    assert gd[0, 1].tolist() == [4.0, 7.0, 11.0, 12.0]
    assert gd_feature_width(3 + k, k) == 1
    with pytest.raises(ValueError, match=r"is not 3 \+ F·K"):
        gd_feature_width(3 + 2 * k, k)


def _reference_forward(net: EquivariantMoE, obs: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The first spelling: context expanded K times beside the GD features, MLPs on (B, K, ·)."""
    ctx, gd = per_gd_observation(obs, k)
    x = torch.cat([ctx.unsqueeze(1).expand(-1, k, -1), gd], dim=-1)
    return net.router(x).squeeze(-1), net.expert(x)


@pytest.mark.parametrize(("k", "f"), [(4, 1), (5, 3), (8, 4), (16, 6)])
def test_the_gathered_rows_are_bit_for_bit_the_expanded_spelling(k: int, f: int) -> None:
    torch.manual_seed(3)
    d = CONTEXT_COLS + f * k
    net = EquivariantMoE(d, 16, k, 4, 8)
    obs = torch.rand(7, d, generator=torch.Generator().manual_seed(4))  # no gradient to o[n] in training
    zx, zo = net(obs)
    rx, ro = _reference_forward(net, obs, k)
    assert torch.equal(zx, rx) and torch.equal(zo, ro)
    wts = torch.rand(zx.shape), torch.rand(zo.shape)
    g = torch.autograd.grad((zx * wts[0]).sum() + (zo * wts[1]).sum(), list(net.parameters()))
    rg = torch.autograd.grad((rx * wts[0]).sum() + (ro * wts[1]).sum(), list(net.parameters()))
    assert all(torch.equal(a, b) for a, b in zip(g, rg))


@pytest.mark.parametrize(("k", "f", "b"), [(4, 4, 1), (6, 6, 3), (64, 4, 2), (3, 1, 5)])
def test_numpy_snapshot_matches_the_torch_actor(k: int, f: int, b: int) -> None:
    torch.manual_seed(5)
    d = CONTEXT_COLS + f * k
    net = EquivariantMoE(d, 64, k, 4, 32)
    obs = torch.rand(b, d, generator=torch.Generator().manual_seed(6)) * 2 - 1
    snap = NumpyInference(net)
    zx_np, zo_np = snap(obs.numpy())
    with torch.no_grad():
        zx, zo = net(obs)
    assert zx_np.dtype == np.float32 and zx_np.shape == (b, k) and zo_np.shape == (b, k, 4)
    np.testing.assert_allclose(zx_np, zx.numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(zo_np, zo.numpy(), rtol=1e-5, atol=1e-6)
    assert snap.masked
    # a snapshot: later changes to the module do not reach it
    with torch.no_grad():
        for prm in net.parameters():
            prm.add_(1.0)
    np.testing.assert_array_equal(snap(obs.numpy())[0], zx_np)


def test_numpy_snapshot_applies_the_expert_mask() -> None:
    """With `train.expert_mask = outlook` the snapshot masks the same ratios as the module."""
    k, f, w = 5, 6, 4
    torch.manual_seed(7)
    net = EquivariantMoE(CONTEXT_COLS + f * k, 16, k, w, 8, ratio_fractions=(0.0, 0.3, 0.6, 1.0))
    obs = torch.rand(9, CONTEXT_COLS + f * k, generator=torch.Generator().manual_seed(8))
    with torch.no_grad():
        zx, zo = net(obs)
    zx_np, zo_np = NumpyInference(net)(obs.numpy())
    masked = zo.numpy() == np.float32(MASKED_LOGIT)
    assert masked.any() and not masked.all()
    np.testing.assert_array_equal(zo_np == np.float32(MASKED_LOGIT), masked)
    np.testing.assert_allclose(zo_np, zo.numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(zx_np, zx.numpy(), rtol=1e-5, atol=1e-6)


def test_the_team_acts_through_the_numpy_snapshot() -> None:
    cfg = load_run_config(None, [*TINY_RUN_SCENARIO, *EQ])
    from agents.team import build_team

    learner, _ = build_learner(cfg)
    team = build_team(cfg.train.team, learner.policy)
    assert isinstance(team.inference, EquivariantMoE)
    assert isinstance(team.frozen().inference, NumpyInference)


def test_one_set_of_weights_runs_at_any_k_and_a_gd_sees_only_its_own_columns() -> None:
    torch.manual_seed(1)
    net = EquivariantMoE(3 + 4 * 8, 16, 8, 4, 8)  # built at K = 8
    obs16 = _obs(3, 16, True, seed=2)
    zx16, zo16 = net(obs16)
    assert zx16.shape == (3, 16) and zo16.shape == (3, 16, 4)
    # the first 8 GDs of the K = 16 observation, as a K = 8 observation: the same outputs
    obs8 = torch.cat(
        [obs16[:, :3], obs16[:, 3:11], obs16[:, 19:27], obs16[:, 35 : 35 + 16]],
        dim=1,
    )
    zx8, zo8 = net(obs8)
    torch.testing.assert_close(zx8, zx16[:, :8])
    torch.testing.assert_close(zo8, zo16[:, :8])


def test_learner_builds_it_and_bad_settings_are_config_errors() -> None:
    cfg = load_run_config(None, [*TINY_RUN_SCENARIO, *EQ])
    learner, _ = build_learner(cfg)
    assert isinstance(learner.policy.inference, EquivariantMoE) and learner.ctx.masked
    default, _ = build_learner(load_run_config(None, TINY_RUN_SCENARIO))
    assert not isinstance(default.policy.inference, EquivariantMoE)
    with pytest.raises(ConfigError, match="train.nets.actor_arch"):
        load_run_config(None, [*TINY_RUN_SCENARIO, *EQ, "train.team.inference_net=monolithic"])


def test_equivariant_training_is_deterministic(tmp_path: Path) -> None:
    tiny = [
        *TINY_RUN_SCENARIO,
        *EQ,
        "train.critic_arch=factorised",
        "train.episodes=6",
        "train.warmup_episodes=2",
        "train.batch_episodes=2",
        "train.replay_episodes=5",
        "train.checkpoint_every=0",
        "train.tensorboard=false",
    ]
    cfg = load_run_config(None, tiny)
    hashes = [
        json.loads((train(cfg, tmp_path / name, progress=False) / "metrics.json").read_text())["training"][
            "parameter_hash"
        ]
        for name in ("a", "b")
    ]
    assert hashes[0] == hashes[1]


def test_a_trained_equivariant_policy_is_evaluated_at_another_k(tmp_path: Path) -> None:
    from marl_uav.runs.evaluate import evaluate_run
    from marl_uav.runs.transfer import at_gds, transferred_config, transferred_policy

    tiny = [
        *TINY_RUN_SCENARIO,
        *EQ,
        "train.critic_arch=factorised",
        "train.team.heading=reference_follower",
        *TINY_SHORT,
    ]
    run = train(load_run_config(None, tiny), tmp_path / "k3", progress=False)
    ev = evaluate_run(run, load=at_gds(5, 3))
    assert ev.world.num_gds == 5 and ev.cfg.scenario.offload.max_offload == 3
    assert 0.0 <= ev.metrics["accuracy"] <= 1.0 and len(ev.metrics["accuracy_per_gd"]) == 5
    # the K = 5 actor holds exactly the K = 3 run's trained weights
    trained = torch.load(run / "policy.pt", weights_only=True)["inference"]
    cfg5, policy = transferred_policy(run, 5, 3)
    assert policy.inference is not None and cfg5.scenario.num_gds == 5
    moved = policy.inference.state_dict()
    assert set(moved) == set(trained) and all(torch.equal(moved[n], trained[n]) for n in trained)
    # what cannot transfer is refused with the field that says why
    with pytest.raises(ConfigError, match="train.team.heading"):
        transferred_config(load_run_config(None, [*TINY_RUN_SCENARIO, *EQ]), 5, 3)
    with pytest.raises(ConfigError, match="train.nets.actor_arch"):
        transferred_config(load_run_config(None, [*TINY_RUN_SCENARIO, "train.team.heading=reference_follower"]), 5, 3)
