"""A real learning test: on a small fixed scenario HDRL-MoE, trained for a few hundred episodes,
beats local-only and a random team by a clear margin on 200 fixed test episodes.

The scenario (K = 3, U = 1, N = 16, the synthetic table, GDs on a small reference circle) is set
so that learning shows in a budget of seconds: the payload is 100 Mbit, so along the path only
ω = 0.2 fits the window (ω = 0.4 and 0.55 fail), and a team must learn *to offload* and *which
ratio gets through*; a random team wastes half its uploads. The learner's budget knobs (4 updates
per episode, batch 32, τ_a = τ_c = 0.02, η_a = 3e-4, γ = 0.5) shorten the critic's credit
horizon; the paper's defaults need its 5000 episodes."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from marl_uav.evaluation import evaluate_team, evaluation_world, reference_points
from marl_uav.evaluation.compare import heuristic_teams
from marl_uav.runs.evaluate import load_policy
from marl_uav.training.config import load_run_config
from marl_uav.training.trainer import train

SCENARIO = [
    "scenario.data.table=synthetic",
    "scenario.data.synthetic_samples=500",
    "scenario.gds.count=3",
    "scenario.offload.max_offload=1",
    "scenario.offload.payload_bits=100000000",
    "scenario.flight.num_slots=16",
    "scenario.flight.mission_s=20",
    "scenario.path.center=[0,100]",
    "scenario.path.radius_m=50",
    "scenario.gds.positions=[[-50,100],[50,100],[0,150]]",
]
BUDGET = [
    "train.episodes=300",
    "train.batch_episodes=32",
    "train.warmup_episodes=32",
    "train.updates_per_episode=4",
    "train.tau_critic=0.02",
    "train.tau_actor=0.02",
    "train.lr_actor=0.0003",
    "train.gamma=0.5",
    "train.checkpoint_every=0",
    "train.tensorboard=false",
]


@pytest.mark.slow
def test_hdrl_moe_learns_to_beat_local_only_and_random(tmp_path: Path) -> None:
    cfg = load_run_config(None, [*SCENARIO, *BUDGET])
    t0 = time.perf_counter()
    out = train(cfg, tmp_path / "learn", progress=False)
    elapsed = time.perf_counter() - t0
    cfg, team = load_policy(out)
    world = evaluation_world(cfg.scenario, cfg.eval)
    n, seed = 200, cfg.eval.seed
    learned = evaluate_team(world, team, episodes=n, seed=seed).metrics["accuracy"]
    local = reference_points(world, episodes=n, seed=seed)["local_only"].metrics["accuracy"]
    rand = evaluate_team(world, heuristic_teams()["random"], episodes=n, seed=seed).metrics["accuracy"]
    print(
        f"learning test: {elapsed:.1f}s training; accuracy learned {learned:.4f}, local {local:.4f}, random {rand:.4f}"
    )
    assert learned >= local + 0.025, (learned, local)
    assert learned >= rand + 0.015, (learned, rand)
