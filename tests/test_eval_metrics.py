"""Evaluation metrics on a hand-built episode whose every number is known by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from marl_uav.config import load_scenario
from marl_uav.evaluation import REQUIRED_METRICS, EvalResult, eval_episode_seeds, evaluate_team
from marl_uav.evaluation.metrics import compute_metrics
from marl_uav.evaluation.rollout import rollout
from marl_uav.logits.table import LogitSplit, LogitTable
from marl_uav.sim import BatchState, World

RIGHT, WRONG = [0.7, 0.2, 0.1], [0.2, 0.7, 0.1]


def hand_table() -> LogitTable:
    """4 samples, label 0, local entropies A > B > C > D (non-IID pools: GD k always sees sample k).
    Rows: local, then UAV at ω = 0.2, 0.4, 0.55."""
    rows = [
        [[0.3, 0.4, 0.3], RIGHT, RIGHT, RIGHT],  # A: wrong locally, right on the UAV
        [[0.2, 0.5, 0.3], RIGHT, RIGHT, RIGHT],  # B: wrong locally, right on the UAV
        [[0.6, 0.3, 0.1], RIGHT, WRONG, RIGHT],  # C: right locally, wrong on the UAV at ω = 0.4
        [[0.9, 0.05, 0.05], RIGHT, RIGHT, RIGHT],  # D: right everywhere
    ]
    p = np.array(rows, dtype=np.float32)
    split = LogitSplit(labels_S=np.zeros(4, dtype=np.int64), p_local_SC=p[:, 0], p_uav_SRC=p[:, 1:])
    return LogitTable(ratios=(0.2, 0.4, 0.55), splits={"test": split, "drl_train": split})


def hand_world() -> World:
    # N = 6 slots of 1.25 s, two periods of 3 slots (decision at slots 1 and 4, windows {1,2}, {4,5}).
    cfg = load_scenario(
        None,
        [
            "flight.num_slots=6",
            "flight.mission_s=7.5",
            "timing.n_sync=3",
            "timing.n_local=1",
            "gds.count=4",
            "gds.positions=[[0.0, 50.0], [-450.0, 950.0], [300.0, 0.0], [-300.0, 500.0]]",
            "offload.max_offload=2",
            "offload.payload_bits=20000000.0",
            "path.kind=waypoints",
            "path.waypoints=[[0.0, 75.0]]",
            "data.stream=non_iid",
        ],
    )
    return World.build(cfg, table=hand_table(), split="test")


class ScriptedTeam:
    """East, east, west, west, (return); period 0: GD0 at ω=0.55 (near: succeeds), GD1 at ω=0.55
    (about 1 km away: fails); period 1: GD2 at ω=0.4 (succeeds, but the UAV answer is wrong),
    GD0 selected at ω=0 (no attempt). GD3 never offloads."""

    def reset(self, seed: int) -> None:
        pass

    def decide(self, world: World, st: BatchState, *, explore: bool) -> tuple[np.ndarray, np.ndarray]:
        sel = np.zeros((st.batch, 4), dtype=bool)
        idx = np.zeros((st.batch, 4), dtype=np.int64)
        if world.schedule.period_of(st.slot) == 0:
            sel[:, [0, 1]], idx[:, [0, 1]] = True, 3
        else:
            sel[:, [0, 2]], idx[:, 2] = True, 2
        return sel, idx

    def heading(self, world: World, st: BatchState, *, explore: bool) -> np.ndarray:
        return np.full(st.batch, 0.0 if st.slot < 2 else np.pi)


def test_hand_built_episode_metrics_are_exact() -> None:
    world = hand_world()
    np.testing.assert_allclose(world.ref_xy_N2, [[0, 0], [0, 30], [0, 60], [0, 60], [0, 30], [0, 0]], atol=1e-9)
    res = evaluate_team(world, ScriptedTeam(), episodes=3, seed=5)
    m = res.metrics
    for key in REQUIRED_METRICS:
        assert key in m
    np.testing.assert_allclose(
        res.trajectories_BN2[0], [[0, 0], [37.5, 0], [75, 0], [37.5, 0], [0, 0], [0, 0]], atol=1e-9
    )
    # Correct: period 0 [1, 0, 1, 1] (GD1's upload fails -> wrong local answer); period 1 [0, 0, 0, 1].
    assert m["accuracy"] == pytest.approx(4 / 8)
    assert m["accuracy_per_gd"] == pytest.approx([0.5, 0.0, 0.5, 1.0])
    assert m["offload_attempts_per_gd"] == [3, 3, 3, 0]
    assert m["offload_successes_per_gd"] == [3, 0, 3, 0]
    assert m["offload_success_ratio_per_gd"] == [1.0, 0.0, 1.0, None]
    assert m["offload_success_ratio_mean"] == pytest.approx(2 / 3)
    assert m["offload_success_ratio"] == pytest.approx(6 / 9)
    assert m["offload_share_per_gd"] == pytest.approx([0.5, 0.5, 0.5, 0.0])
    assert m["offload_ratio_mean_per_gd"][:3] == pytest.approx([0.55, 0.55, 0.4])
    assert m["offload_ratio_mean_per_gd"][3] is None
    dev_sq = [0.0, 37.5**2 + 30**2, 75**2 + 60**2, 37.5**2 + 60**2, 30**2, 0.0]
    d_dev = math.sqrt(sum(dev_sq) / 6)  # 53.91 m
    assert m["d_dev_mean"] == pytest.approx(d_dev) and m["d_dev_max"] == pytest.approx(d_dev)
    assert m["constraint_satisfied_share"] == 1.0
    ce = -np.log(np.float32([0.7, 0.2, 0.6, 0.9, 0.3, 0.2, 0.2, 0.9]).astype(np.float64))
    assert m["cross_entropy_mean"] == pytest.approx(ce.mean(), rel=1e-9)
    lam = world.cfg.reward.deviation_weight
    assert m["reward_inference_mean"] == pytest.approx(-ce.sum(), rel=1e-9)
    assert m["reward_deviation_mean"] == pytest.approx(-lam * sum(dev_sq) / 1e6, rel=1e-9)
    assert m["reward_mean"] == pytest.approx(-ce.sum() - lam * sum(dev_sq) / 1e6, rel=1e-9)
    assert res.d_dev_B.shape == (3,) and res.accuracy_B.tolist() == [0.5] * 3
    assert res.episode_seeds == tuple(eval_episode_seeds(5, 3))


def test_d_max_share_counts_episodes_within_the_limit() -> None:
    world = hand_world()
    import dataclasses

    tight = dataclasses.replace(world.cfg, reward=dataclasses.replace(world.cfg.reward, d_max_m=50.0))
    w2 = World.build(tight, table=world.table, split="test")
    m = evaluate_team(w2, ScriptedTeam(), episodes=2, seed=0).metrics
    assert m["constraint_satisfied_share"] == 0.0 and m["d_max_m"] == 50.0


def test_metrics_are_json_ready_and_nan_free() -> None:
    import json

    world = hand_world()
    res = evaluate_team(world, ScriptedTeam(), episodes=2, seed=1)
    text = json.dumps(res.metrics, allow_nan=False)
    assert "NaN" not in text and json.loads(text)["offload_success_ratio_per_gd"][3] is None


def test_episode_seeds_are_fixed_and_validated() -> None:
    assert eval_episode_seeds(3, 4) == eval_episode_seeds(3, 4)
    assert eval_episode_seeds(3, 4) != eval_episode_seeds(4, 4)
    assert eval_episode_seeds(3, 6)[:4] != [] and len(set(eval_episode_seeds(3, 50))) == 50
    with pytest.raises(ValueError, match="episodes"):
        eval_episode_seeds(0, 0)


def test_from_rollout_matches_compute_metrics() -> None:
    world = hand_world()
    ro = rollout(world, ScriptedTeam(), [1, 2])
    assert EvalResult.from_rollout(world, ro).metrics == compute_metrics(world, ro)
