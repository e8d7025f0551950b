"""The per-GD channel outlook in o[n] (`observation.outlook`, issue 21 item 3): what each GD's
window would carry this period with the UAV on its duty path — the knowledge
`bayes_foresight` on the reference path has — computed by the sim's own capacity function,
placed where the per-GD readers (equivariant actor, factorised critic) look for it."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from agents.equivariant import EquivariantMoE, gd_feature_width, per_gd_observation
from agents.heuristics import trajectory_capacity
from marl_uav.config import ChannelConfig, ObservationConfig
from marl_uav.hdrl.factorised_critic import GD_FEATURES, GDGeometry
from marl_uav.sim.core import advance, reset
from marl_uav.sim.observe import ObsLayout, duty_outlook, observation
from marl_uav.sim.offload import max_feasible_ratio_index
from marl_uav.sim.world import World
from marl_uav.training.config import load_run_config
from marl_uav.training.trainer import train

from .conftest import TINY_TRAIN, small_scenario

STRUCTURED_CHANNEL = [
    "scenario.observation.outlook=true",
    "scenario.observation.extra_features=true",
    "train.actor_arch=equivariant",
    "train.critic_arch=factorised",
]
"""configs/train/structured_channel.yaml without the mask, as --set overrides."""

LOG_DISTANCE = ChannelConfig(model="log_distance", path_loss_exponent=5.0, ref_distance_m=100.0)


def _world(extra: bool, outlook: bool = True, channel: ChannelConfig | None = None) -> World:
    sc = small_scenario(observation=ObservationConfig(extra_features=extra, outlook=outlook))
    if channel is not None:
        sc = dataclasses.replace(sc, channel=channel)
    return World.build(sc)


@pytest.mark.parametrize("channel", [None, LOG_DISTANCE])
def test_outlook_is_the_reference_path_capacity_bayes_foresight_sees(channel: ChannelConfig | None) -> None:
    world = _world(extra=False, channel=channel)
    k = world.num_gds
    cap_PK = trajectory_capacity(world, world.ref_xy_N2[None])[0]
    d = world.cfg.offload.payload_bits
    ratios = world.ratios_W
    out = duty_outlook(world)
    assert out.shape == (world.schedule.num_periods, 2 * k) and out.dtype == np.float32
    np.testing.assert_allclose(out[:, :k], cap_PK / (cap_PK + ratios[-1] * d), rtol=1e-6)
    fit = ratios[max_feasible_ratio_index(cap_PK, ratios, d)] / ratios[-1]
    np.testing.assert_allclose(out[:, k:], fit, rtol=1e-6)
    # a scenario where the channel binds: some (GD, period) pairs fit only a smaller ratio
    if channel is not None:
        assert 0.0 < float(np.mean(out[:, k:] < 1.0)) < 1.0
    assert duty_outlook(world) is out  # computed once per world
    assert not out.flags.writeable


@pytest.mark.parametrize("extra", [False, True])
def test_observation_carries_the_current_periods_outlook_last_and_in_bounds(extra: bool) -> None:
    world = _world(extra)
    k = world.num_gds
    layout = ObsLayout.of(world)
    cols = 1 + 3 * extra + 2
    assert world.cfg.observation.per_gd_columns == cols and layout.obs_dim == 3 + cols * k
    plain = World.build(dataclasses.replace(world.cfg, observation=ObservationConfig(extra_features=extra)))
    st, st_plain = reset(world, [0, 1]), reset(plain, [0, 1])
    table = duty_outlook(world)
    zeros_h = np.zeros(2)
    seen = set()
    for slot in range(world.num_slots):
        o = observation(world, st)
        assert o.shape == (2, layout.obs_dim)
        # the columns before the outlook are the observation without it, bit for bit
        np.testing.assert_array_equal(o[:, : 3 + (cols - 2) * k], observation(plain, st_plain))
        period = world.schedule.period_of(slot)
        seen.add(period)
        np.testing.assert_array_equal(o[:, 3 + (cols - 2) * k :], np.broadcast_to(table[period], (2, 2 * k)))
        assert np.all(o >= layout.obs_low - 1e-6) and np.all(o <= layout.obs_high + 1e-6)
        advance(world, st, zeros_h)
        advance(plain, st_plain, zeros_h)
    assert len(seen) == world.schedule.num_periods


def test_per_gd_readers_find_the_outlook_columns() -> None:
    k = 3
    for f, layout in ((3, "t + outlook"), (6, "t + extra + outlook")):
        obs = torch.arange(3 + f * k, dtype=torch.float32).unsqueeze(0)
        assert gd_feature_width(obs.shape[1], k) == f, layout
        _, gd = per_gd_observation(obs, k)
        # GD 1's outlook: capacity share at (outlook start) + 1, fitting ratio at + k + 1
        start = 3 + (f - 2) * k
        assert gd[0, 1, -2:].tolist() == [start + 1.0, start + k + 1.0]
    with pytest.raises(ValueError, match=r"is not 3 \+ F·K"):
        gd_feature_width(3 + 5 * k, k)
    # equivariance holds with the outlook: permuting GDs permutes the outputs
    torch.manual_seed(0)
    net = EquivariantMoE(3 + 6 * k, 8, k, 4, 8)
    obs = torch.rand(4, 3 + 6 * k)
    perm = torch.tensor([2, 0, 1])
    blocks = [obs[:, :3]] + [obs[:, 3 + i * k : 3 + (i + 1) * k][:, perm] for i in range(2)]
    rel = obs[:, 3 + 2 * k : 3 + 4 * k].reshape(-1, k, 2)[:, perm].reshape(-1, 2 * k)
    ol = [obs[:, 3 + 4 * k + i * k : 3 + 4 * k + (i + 1) * k][:, perm] for i in range(2)]
    zx, zo = net(obs)
    zx_p, zo_p = net(torch.cat([*blocks, rel, *ol], dim=1))
    torch.testing.assert_close(zx_p, zx[:, perm])
    torch.testing.assert_close(zo_p, zo[:, perm])


def test_factorised_critic_features_append_the_outlook() -> None:
    world = _world(extra=True)
    geo = GDGeometry.of(world)
    k = world.num_gds
    assert geo.feature_width == GD_FEATURES + 2
    obs = observation(world, reset(world, [0, 1, 2]))
    f = geo.features(torch.from_numpy(obs)).numpy()
    assert f.shape == (3, k, GD_FEATURES + 2)
    table = duty_outlook(world)[0]
    np.testing.assert_array_equal(f[:, :, GD_FEATURES], np.broadcast_to(table[:k], (3, k)))
    np.testing.assert_array_equal(f[:, :, GD_FEATURES + 1], np.broadcast_to(table[k:], (3, k)))
    without = GDGeometry.of(_world(extra=True, outlook=False))
    assert without.feature_width == GD_FEATURES and without.outlook_col is None


def test_training_with_the_outlook_is_deterministic(tmp_path) -> None:  # type: ignore[no-untyped-def]
    over = [*TINY_TRAIN, *STRUCTURED_CHANNEL]
    hashes = []
    for i in range(2):
        cfg = load_run_config(None, over)
        run = train(cfg, tmp_path / f"r{i}", progress=False)
        hashes.append(json.loads((run / "metrics.json").read_text())["training"]["parameter_hash"])
    assert hashes[0] == hashes[1]


def test_expert_mask_needs_its_inputs_and_masks_what_does_not_fit() -> None:
    from agents.equivariant import MASKED_LOGIT
    from marl_uav.schema import ConfigError
    from marl_uav.training.build import build_learner

    with pytest.raises(ConfigError, match="train.nets.expert_mask: outlook masks the equivariant experts"):
        load_run_config(None, ["train.expert_mask=outlook", "scenario.observation.outlook=true"])
    with pytest.raises(ConfigError, match="set scenario.observation.outlook=true"):
        load_run_config(None, ["train.expert_mask=outlook", "train.actor_arch=equivariant"])
    cfg = load_run_config(
        None,
        [
            "scenario.data.table=synthetic",
            "scenario.observation.outlook=true",
            "scenario.observation.extra_features=true",
            "train.actor_arch=equivariant",
            "train.expert_mask=outlook",
        ],
    )
    learner, world = build_learner(cfg)
    assert learner.policy.inference is not None
    k = world.num_gds
    st = reset(world, list(range(4)))
    table = duty_outlook(world)
    ratios = world.ratios_W / world.ratios_W[-1]
    for _ in range(world.num_slots):
        o = observation(world, st)
        _, zo = learner.policy.inference(torch.from_numpy(o))
        period = world.schedule.period_of(st.slot)
        fits = ratios[None, :] <= table[period, k:][:, None] + 1e-7  # (K, W)
        assert fits[:, 0].all()
        masked = (zo == MASKED_LOGIT).numpy()
        np.testing.assert_array_equal(masked, np.broadcast_to(~fits, masked.shape))
        advance(world, st, np.zeros(4))
    # the paper's scenario binds the largest ratios somewhere, so the mask is not vacuous
    assert (table[:, k:] < 1.0).any()


def _exploring_rollout(run_dir: Path, extra: list[str]) -> tuple[World, Any]:
    """A tiny masked-experts run trained into `run_dir`, then 8 exploring evaluation episodes of
    its policy: (the evaluation world, their rollout)."""
    from marl_uav.evaluation.metrics import evaluate_team, evaluation_world
    from marl_uav.runs.evaluate import load_policy

    over = [*TINY_TRAIN, *STRUCTURED_CHANNEL, "train.expert_mask=outlook", *extra]
    cfg, team = load_policy(train(load_run_config(None, over), run_dir, progress=False))
    world = evaluation_world(cfg.scenario, cfg.eval)
    return world, evaluate_team(world, team, episodes=8, seed=cfg.eval.seed, explore=True).rollout


def test_masked_experts_attempt_only_ratios_the_outlook_allows(tmp_path) -> None:  # type: ignore[no-untyped-def]
    world, ro = _exploring_rollout(tmp_path / "ft", ["train.team.heading=reference_follower"])
    k = world.num_gds
    fit_PK = duty_outlook(world)[:, k:]
    frac_BPK = ro.ratio_BPK / world.ratios_W[-1]
    assert ro.offloaded_BPK.any() and (fit_PK < 1.0).any()  # the tiny scenario's channel binds
    # exploring too (Gumbel noise on the logits), no attempt exceeds what the outlook allows
    assert np.all(frac_BPK[ro.offloaded_BPK] <= np.broadcast_to(fit_PK, frac_BPK.shape)[ro.offloaded_BPK] + 1e-6)


# -- the outlook of the flight to come (`observation.outlook_of = flight`) ------------------------------
def _flight_world(channel: ChannelConfig | None = LOG_DISTANCE) -> World:
    obs = ObservationConfig(extra_features=True, outlook=True, outlook_of="flight")
    sc = small_scenario(observation=obs)
    return World.build(sc if channel is None else dataclasses.replace(sc, channel=channel))


def _expected_outlook(world: World, cap_BK: np.ndarray) -> np.ndarray:
    """The two outlook columns from capacities, spelled out (duty_outlook's formula)."""
    ratios, d = world.ratios_W, world.cfg.offload.payload_bits
    fit = ratios[max_feasible_ratio_index(cap_BK, ratios, d)] / ratios[-1]
    return np.concatenate([cap_BK / (cap_BK + ratios[-1] * d), fit], axis=1)


@pytest.mark.parametrize("channel", [None, LOG_DISTANCE])
def test_flight_outlook_is_the_window_capacity_with_the_current_offset_held(channel: ChannelConfig | None) -> None:
    world = _flight_world(channel)
    k = world.num_gds
    ref = world.ref_xy_N2
    st = reset(world, [0, 1, 2])
    rng = np.random.default_rng(0)
    off_path = 0
    for slot in range(world.num_slots):
        o = observation(world, st)
        period = world.schedule.period_of(slot)
        # the whole mission's reference path shifted by each episode's offset now: its period-p
        # window capacity, by the function the channel-aware heuristics use
        shifted_BN2 = ref[None] + (st.q_B2 - ref[slot])[:, None, :]
        cap_BK = trajectory_capacity(world, shifted_BN2)[:, period]
        np.testing.assert_allclose(o[:, 3 + 4 * k :], _expected_outlook(world, cap_BK), rtol=1e-5, atol=1e-6)
        off_path += int(np.any(np.abs(o[:, 3 + 4 * k :] - duty_outlook(world)[period]) > 1e-3))
        advance(world, st, rng.uniform(-np.pi, np.pi, 3))
    assert off_path > 0  # random headings leave the path, and the outlook follows


def test_flight_outlook_is_the_duty_outlook_on_the_path_and_grows_toward_a_gd() -> None:
    world = _flight_world()
    k = world.num_gds
    table = duty_outlook(world)
    st = reset(world, [0])
    for slot in range(world.num_slots):
        period = world.schedule.period_of(slot)
        on_path = dataclasses.replace(st, q_B2=world.ref_xy_N2[slot][None].copy())
        np.testing.assert_allclose(observation(world, on_path)[0, 3 + 4 * k :], table[period], rtol=1e-5, atol=1e-6)
        if world.schedule.decision_slot(period) == slot:
            # halfway from the path to GD 0: its window carries more, the others' no more than far
            near = dataclasses.replace(st, q_B2=((world.ref_xy_N2[slot] + world.gd_xy_K2[0]) / 2)[None])
            o_near = observation(world, near)[0, 3 + 4 * k :]
            assert o_near[0] > table[period, 0]
        advance(world, st, np.zeros(1))


def test_flight_outlook_needs_the_outlook_columns() -> None:
    from marl_uav.schema import ConfigError

    with pytest.raises(ConfigError, match="outlook_of: flight .* set observation.outlook=true"):
        ObservationConfig(outlook_of="flight")
    with pytest.raises(ConfigError, match="outlook_of: 'hover' is not one of"):
        load_run_config(None, ["scenario.observation.outlook=true", "scenario.observation.outlook_of=hover"])


def test_masked_experts_follow_the_flight_outlook(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """With the flight outlook the mask reads the outlook of the UAV's own flight: every attempted
    ratio fits the outlook o[n] held at the decision (the held-offset capacity), on a learned,
    wandering UAV too."""
    world, ro = _exploring_rollout(tmp_path / "moe", ["scenario.observation.outlook_of=flight"])
    k = world.num_gds
    ref = world.ref_xy_N2
    fit_BPK = np.ones(ro.ratio_BPK.shape)
    for p in range(world.schedule.num_periods):
        d = world.schedule.decision_slot(p)
        if d is None:
            continue
        q_B2 = ro.traj_BN2[:, d]
        cap_BK = trajectory_capacity(world, ref[None] + (q_B2 - ref[d])[:, None, :])[:, p]
        fit_BPK[:, p] = _expected_outlook(world, cap_BK)[:, k:]
    frac_BPK = ro.ratio_BPK / world.ratios_W[-1]
    assert ro.offloaded_BPK.any() and (fit_BPK < 1.0).any()  # the mask binds somewhere
    assert np.all(frac_BPK[ro.offloaded_BPK] <= fit_BPK[ro.offloaded_BPK] + 1e-6)
