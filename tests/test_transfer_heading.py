"""Transferring the inference actor of a run with a learned heading onto a heuristic heading at
another K (`marl_uav.runs.transfer`, `heading=`): the learned router and experts of an
HDRL-MoE run, flying the reference path at K'."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from marl_uav.runs.evaluate import evaluate_run
from marl_uav.runs.transfer import at_gds, transferred_config, transferred_policy
from marl_uav.schema import ConfigError
from marl_uav.training.config import load_run_config
from marl_uav.training.trainer import train

from .conftest import TINY_RUN_SCENARIO, TINY_SHORT

EQ = ["train.actor_arch=equivariant", "scenario.observation.extra_features=true"]


def test_hdrl_moe_inference_actor_transfers_onto_the_reference_path(tmp_path: Path) -> None:
    tiny = [
        *TINY_RUN_SCENARIO,
        *EQ,
        "train.critic_arch=factorised",
        *TINY_SHORT,
    ]
    cfg = load_run_config(None, tiny)
    assert cfg.train.team.learns_heading
    run = train(cfg, tmp_path / "k3", progress=False)
    with pytest.raises(ConfigError, match="transfer onto one"):
        transferred_config(cfg, 5, 3)
    with pytest.raises(ConfigError, match="expected a heuristic heading"):
        transferred_config(cfg, 5, 3, heading="learned")
    moved = transferred_config(cfg, 5, 3, heading="reference_follower")
    assert moved.train.team.heading == "reference_follower" and not moved.train.team.learns_heading
    assert moved.train.team.learns_router and moved.train.team.learns_experts
    ev = evaluate_run(run, load=at_gds(5, 3, heading="reference_follower"))
    assert ev.world.num_gds == 5 and len(ev.metrics["accuracy_per_gd"]) == 5
    # it flies the reference path: its deviation is the reference follower's
    ref = ev.bounds["greedy_reference_path"]
    assert ev.metrics["d_dev_mean"] == pytest.approx(ref.metrics["d_dev_mean"])
    trained = torch.load(run / "policy.pt", weights_only=True)["inference"]
    _, policy = transferred_policy(run, 5, 3, heading="reference_follower")
    assert policy.inference is not None and policy.uav is None
    state = policy.inference.state_dict()
    assert all(torch.equal(state[n], trained[n]) for n in trained)
