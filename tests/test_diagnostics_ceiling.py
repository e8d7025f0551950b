"""The channel-aware rank-correlation ceiling (`rank_corr_ceiling(states, channel=True)`): the
entropies of the GDs whose upload fits, the reference where the channel binds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from marl_uav.training.build import build_learner
from marl_uav.training.config import load_run_config
from marl_uav.training.diagnostics import DiagnosticStates, _row_corr, rank_corr_ceiling

TRADEOFF = Path(__file__).resolve().parents[1] / "configs" / "tradeoff.yaml"


def test_channel_aware_ceiling_scores_only_the_gds_that_fit() -> None:
    learner, world = build_learner(load_run_config(TRADEOFF, ["scenario.data.table=synthetic"]))
    states = DiagnosticStates.build(world, learner, seed=0, episodes=4, critic_state=False)
    fits = states.fits_DK
    assert fits.shape == states.entropy_DK.shape and fits.dtype == bool
    assert 0.0 < fits.mean() < 1.0  # the channel binds for some GDs at some states, not for all
    # a GD that does not fit has realised gain 0 in every candidate that holds it
    cand = states.candidates_CK.numpy().astype(np.float64)
    t = np.where(fits, states.entropy_DK, 0.0)
    assert rank_corr_ceiling(states, channel=True) == pytest.approx(_row_corr(t @ cand.T, states.gain_DC))
    # knowing the channel is the better reference there
    assert rank_corr_ceiling(states, channel=True) > rank_corr_ceiling(states)


STRUCTURED_CHANNEL = [
    "scenario.data.table=synthetic",
    "scenario.observation.outlook=true",
    "scenario.observation.extra_features=true",
    "train.actor_arch=equivariant",
    "train.critic_arch=factorised",
]


def test_rank_corr_probes_masked_experts_only_at_ratios_they_may_take() -> None:
    """Where the experts' mask forbids the smallest upload ratio, the critic is scored at ratio 0
    (the action it was trained on there); without a mask, at the smallest upload ratio."""
    from agents.equivariant import feasible_ratios
    from marl_uav.training.diagnostics import probe_ratios

    masked, world = build_learner(load_run_config(TRADEOFF, [*STRUCTURED_CHANNEL, "train.expert_mask=outlook"]))
    plain, _ = build_learner(load_run_config(TRADEOFF, STRUCTURED_CHANNEL))
    states = DiagnosticStates.build(world, masked, seed=0, episodes=4, critic_state=False)
    k = world.num_gds
    allowed = feasible_ratios(states.obs_DO, k, masked.policy.inference.fractions_W)[:, :, 1].numpy()
    assert 0.0 < allowed.mean() < 1.0  # the trade-off channel forbids ω_1 for some GDs at some states
    om = probe_ratios(masked, states.obs_DO, k).numpy()
    assert np.all(om.sum(axis=-1) == 1.0)
    np.testing.assert_array_equal(om[:, :, 1] == 1.0, allowed)
    np.testing.assert_array_equal(om[:, :, 0] == 1.0, ~allowed)
    om_plain = probe_ratios(plain, states.obs_DO, k).numpy()
    assert np.all(om_plain[:, :, 1] == 1.0) and np.all(om_plain.sum(axis=-1) == 1.0)
