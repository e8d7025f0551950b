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
