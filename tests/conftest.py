"""Shared fixtures: configs derived from the real default scenario, shrunk, with the synthetic
table (tests never depend on the shipped table's contents unless they say so)."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from pathlib import Path

import pytest

from marl_uav.config import DataConfig, ScenarioConfig

TINY_RUN_SCENARIO = [
    "scenario.data.table=synthetic",
    "scenario.data.synthetic_samples=200",
    "scenario.gds.count=3",
    "scenario.offload.max_offload=2",
    "scenario.flight.num_slots=13",
    "scenario.flight.mission_s=16.25",
]
"""`--set` overrides of a tiny run (K = 3, U = 2, N = 13 with N_sync = 4) shared by the trainer
tests; each file appends its own train.* budget."""

TINY_TRAIN = [
    *TINY_RUN_SCENARIO,
    "train.episodes=6",
    "train.warmup_episodes=2",
    "train.batch_episodes=2",
    "train.replay_episodes=4",
    "train.checkpoint_every=3",
    "train.tensorboard=false",
    "eval.episodes=4",
]
"""A tiny training budget (6 episodes, updates from the third) on the tiny scenario."""

TINY_PLANNED = [
    "train.team.heading=planned",
    "train.plan_grid=1",
    "train.plan_explore=1.0",
    "train.episodes=15",
    "scenario.observation.outlook=true",
    "scenario.observation.outlook_of=plan",
]
"""Overrides of a planned team on the tiny scenario (`train.team.heading: planned`): 5 plans
(reference, 3 probes, 1 hover), 3 halving rounds of 5 episodes."""


TINY_SHORT = [
    "train.episodes=4",
    "train.warmup_episodes=2",
    "train.batch_episodes=2",
    "train.replay_episodes=4",
    "train.checkpoint_every=0",
    "train.tensorboard=false",
    "eval.episodes=2",
]
"""An even shorter training budget (4 episodes, no checkpoints) for tests that only need a
trained policy to exist."""


PAPER_UPDATE = Path(__file__).resolve().parents[1] / "configs" / "train" / "paper_update.yaml"
"""The paper-exact update path (every learning switch at the paper's value)."""


def small_scenario(**sections: object) -> ScenarioConfig:
    """The default scenario with the synthetic table, plus section replacements."""
    base = ScenarioConfig(data=DataConfig(table="synthetic", synthetic_samples=400))
    return dataclasses.replace(base, **sections)  # type: ignore[arg-type]


@pytest.fixture
def one_thread() -> Iterator[None]:
    """Tiny networks: torch on one thread (its pool only adds contention on a shared machine)."""
    torch = pytest.importorskip("torch")
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def scenario() -> ScenarioConfig:
    return small_scenario()
