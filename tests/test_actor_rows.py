"""`train.actor_gd_rows` (ours, a speed knob for large K): the actor step on the mini-batch's
first episodes within a per-GD row budget, its −Q term scaled to estimate the whole batch's;
the critic step keeps the whole batch. Off (None) it is the update as before, bit for bit."""

from __future__ import annotations

import json

import pytest
import torch

from agents.learned import ExplorationNoise
from agents.team import build_team
from agents.team_spec import TeamSpec
from marl_uav.hdrl import paths
from marl_uav.hdrl.context import UpdateInputs
from marl_uav.hdrl.learner import Learner
from marl_uav.hdrl.replay import ReplayBatch
from marl_uav.schema import ConfigError
from marl_uav.sim.rng import stream
from marl_uav.training.build import build_learner
from marl_uav.training.collector import Exploration, collect_batched
from marl_uav.training.config import load_run_config
from marl_uav.training.trainer import train, with_fingerprint

from .conftest import TINY_TRAIN

OURS = ["train.critic_arch=factorised", "train.actor_arch=equivariant", "scenario.observation.extra_features=true"]


def _hash(tmp_path, name: str, extra: list[str]) -> str:  # type: ignore[no-untyped-def]
    run = train(
        load_run_config(None, [*TINY_TRAIN, *OURS, "train.batch_episodes=4", *extra]), tmp_path / name, progress=False
    )
    return str(json.loads((run / "metrics.json").read_text())["training"]["parameter_hash"])


def test_a_budget_the_batch_fits_in_is_the_update_as_before_and_a_smaller_one_changes_it(tmp_path) -> None:  # type: ignore[no-untyped-def]
    whole = _hash(tmp_path, "none", [])
    assert _hash(tmp_path, "big", ["train.actor_gd_rows=100000"]) == whole
    small = _hash(tmp_path, "small", ["train.actor_gd_rows=1"])
    assert small != whole
    assert _hash(tmp_path, "small2", ["train.actor_gd_rows=1"]) == small  # same seed, same result


def test_actor_inputs_are_the_first_episodes_within_the_budget() -> None:
    def learner_with(rows: int | None) -> Learner:
        over = [*TINY_TRAIN, *OURS] + ([] if rows is None else [f"train.actor_gd_rows={rows}"])
        return build_learner(load_run_config(None, over))[0]

    cfg = load_run_config(None, [*TINY_TRAIN, *OURS])
    whole, world = build_learner(cfg)
    team = build_team(TeamSpec(heading="reference_follower", router="greedy_entropy", experts="max_feasible"))
    batch, _ = collect_batched(
        world, team, list(range(6)), Exploration(1.0, 1.0, 0.0), ExplorationNoise(stream(0, "t")), critic_state=False
    )
    rb = ReplayBatch(**{n: torch.from_numpy(a) for n, a in with_fingerprint(batch, 0, cfg).arrays().items()})
    p, k = whole.ctx.index.num_periods, world.num_gds
    s = paths.update_inputs(whole.ctx, rb, 0.0, 0.5)

    def actor_batch(learner: Learner) -> tuple[UpdateInputs, float]:
        return learner.ctx.actor_batch(learner.ctx, s)

    same, scale = actor_batch(whole)
    assert same is s and scale == 1.0  # None: the whole batch
    assert actor_batch(learner_with(6 * p * k))[0] is s  # a budget the batch fits in
    sub, scale = actor_batch(learner_with(2 * p * k + 1))  # room for 2 of the 6 episodes
    assert scale == 3.0 and sub.r_BN.shape[0] == 2 and sub.batch.size == 2
    assert sub.gd_RKF is not None and s.gd_RKF is not None
    torch.testing.assert_close(sub.gd_RKF, s.gd_RKF[: 2 * p])
    torch.testing.assert_close(sub.batch.obs_BND, s.batch.obs_BND[:2])
    torch.testing.assert_close(sub.cobs_now_BNC, s.cobs_now_BNC[:2])
    one, scale = actor_batch(learner_with(1))  # less than one episode's rows: one episode
    assert one.batch.size == 1 and scale == 6.0


def test_actor_gd_rows_must_be_positive() -> None:
    with pytest.raises(
        ConfigError, match=r"train.update.actor_gd_rows: must be >= 1 \(or null: the whole batch\), got 0"
    ):
        load_run_config(None, ["train.actor_gd_rows=0"])
