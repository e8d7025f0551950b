"""Reference points: the orderings that must hold, on the same fixed episodes."""

from __future__ import annotations

import numpy as np
import pytest

from agents.base import ComposedTeam
from agents.heuristics import (
    FixedRatio,
    GenieTeam,
    GreedyEntropyRouter,
    LocalOnly,
    MaxFeasibleRatio,
    RandomExperts,
    RandomHeading,
    RandomRouter,
    ReferenceFollower,
)
from marl_uav.config import load_scenario
from marl_uav.evaluation import compare_teams, evaluate_team, reference_points, relaxed_world
from marl_uav.logits.table import LogitSplit, LogitTable
from marl_uav.sim import World

SMALL = [
    "data.table=synthetic",
    "data.synthetic_samples=300",
    "gds.count=5",
    "offload.max_offload=2",
    "timing.n_sync=5",
    "timing.n_local=2",
]
EPISODES = 24


@pytest.fixture(scope="module")
def world() -> World:
    return World.build(load_scenario(None, SMALL), split="test")


def _teams() -> dict[str, ComposedTeam]:
    return {
        "greedy_reference_path": ComposedTeam(ReferenceFollower(), GreedyEntropyRouter(), MaxFeasibleRatio()),
        "random": ComposedTeam(RandomHeading(), RandomRouter(), RandomExperts()),
        "random_heading_greedy": ComposedTeam(RandomHeading(), GreedyEntropyRouter(), MaxFeasibleRatio()),
        "max_ratio": ComposedTeam(ReferenceFollower(), GreedyEntropyRouter(), FixedRatio(-1)),
    }


def test_orderings_that_must_hold(world: World) -> None:
    bounds = reference_points(world, episodes=EPISODES, seed=3)
    acc = {k: v.accuracy_B for k, v in bounds.items()}
    genie = acc["genie"]
    assert np.all(genie >= acc["local_only"]) and np.all(genie >= acc["genie_reference_path"])
    assert np.all(acc["genie_reference_path"] >= acc["local_only"])
    assert genie.mean() > acc["local_only"].mean()  # the bound is informative here
    for name, team in _teams().items():
        res = evaluate_team(world, team, episodes=EPISODES, seed=3)
        assert res.episode_seeds == bounds["genie"].episode_seeds, name
        assert np.all(res.accuracy_B <= genie), name
        own = reference_points(world, episodes=EPISODES, seed=3, policy_trajectories=res.trajectories_BN2)
        on_path = own["genie_policy_path"]
        assert np.all(res.accuracy_B <= on_path.accuracy_B), name
        assert np.all(on_path.accuracy_B <= genie), name
        np.testing.assert_allclose(on_path.trajectories_BN2, res.trajectories_BN2, atol=1e-6)
        # Restricted to feasible uploads: every upload the path genie tries succeeds.
        assert on_path.metrics["offload_success_ratio"] in (1.0, None), name


def test_bound_shapes(world: World) -> None:
    b = reference_points(world, episodes=EPISODES, seed=0)
    assert b["local_only"].metrics["offload_share"] == 0.0
    assert b["local_only"].metrics["offload_success_ratio_per_gd"] == [None] * 5
    c = b["ceiling"].metrics
    assert c["offload_share"] == 1.0 and c["offload_success_ratio"] == 1.0
    assert c["offload_ratio_mean_per_gd"] == pytest.approx([0.55] * 5)
    assert b["genie"].metrics["offload_success_ratio"] == 1.0
    assert max(b["genie"].rollout.offloaded_BPK.sum(axis=2).ravel()) <= 2
    assert b["local_only"].metrics["d_dev_mean"] < 16.0
    assert "genie_policy_path" not in b


def test_genie_without_u_limit_dominates_the_ceiling(world: World) -> None:
    # Always true: with U = K and no channel the genie may answer like the ceiling for every GD.
    ceiling = reference_points(world, episodes=EPISODES, seed=1)["ceiling"]
    relaxed = relaxed_world(world, no_u_limit=True)
    genie_all = evaluate_team(relaxed, GenieTeam(), episodes=EPISODES, seed=1)
    assert np.all(genie_all.accuracy_B >= ceiling.accuracy_B)


def test_ceiling_need_not_dominate_the_genie() -> None:
    # Every sample right locally, wrong at max ω: the ceiling falls below the floor and the genie.
    right, wrong = [0.8, 0.1, 0.1], [0.1, 0.8, 0.1]
    p = np.array([[right, right, right, wrong]] * 6, dtype=np.float32)
    p[:, 0] = [[0.5 + 0.05 * i, 0.5 - 0.05 * i, 0.0] for i in range(6)]  # distinct entropies, all right
    split = LogitSplit(labels_S=np.zeros(6, dtype=np.int64), p_local_SC=p[:, 0], p_uav_SRC=p[:, 1:])
    table = LogitTable(ratios=(0.2, 0.4, 0.55), splits={"test": split, "drl_train": split})
    w = World.build(load_scenario(None, ["gds.count=3", "offload.max_offload=1"]), table=table, split="test")
    b = reference_points(w, episodes=4, seed=0)
    assert b["ceiling"].metrics["accuracy"] == 0.0
    assert b["genie"].metrics["accuracy"] == 1.0 == b["local_only"].metrics["accuracy"]


def test_same_seed_same_result(world: World) -> None:
    t1 = ComposedTeam(RandomHeading(), RandomRouter(), RandomExperts())
    t2 = ComposedTeam(RandomHeading(), RandomRouter(), RandomExperts())
    a = evaluate_team(world, t1, episodes=6, seed=9)
    b = evaluate_team(world, t2, episodes=6, seed=9)
    c = evaluate_team(world, t1, episodes=6, seed=9)  # reset(seed) makes a reused team repeat itself
    assert a.metrics == b.metrics == c.metrics
    np.testing.assert_array_equal(a.trajectories_BN2, c.trajectories_BN2)
    assert evaluate_team(world, t1, episodes=6, seed=10).metrics != a.metrics


def test_bad_policy_trajectories_are_named(world: World) -> None:
    with pytest.raises(ValueError, match="policy_trajectories"):
        reference_points(world, episodes=4, seed=0, policy_trajectories=np.zeros((3, world.num_slots, 2)))


def test_compare_teams_table(world: World) -> None:
    teams = {"local": ComposedTeam(ReferenceFollower(), GreedyEntropyRouter(), LocalOnly())}
    cmp = compare_teams(world, teams, episodes=6, seed=2, title="t")
    names = [r.name for r in cmp.table.rows]
    assert names == ["local", "genie_policy_path:local", "local_only", "genie_reference_path", "genie", "ceiling"]
    d = cmp.table.to_dict()
    row = d["rows"][0]
    assert row["cells"]["headroom"]["mean"] == pytest.approx(0.0)
    assert d["rows"][4]["cells"]["headroom"]["mean"] == pytest.approx(1.0)


def test_service_deviations_probe_flights() -> None:
    from marl_uav.evaluation import service_deviations

    positions = "gds.positions=[[0.0, 300.0], [450.0, 20.0], [-480.0, 990.0]]"
    overrides = ["data.table=synthetic", "data.synthetic_samples=100", "gds.count=3", "offload.max_offload=1"]
    cfg = load_scenario(None, [*overrides, positions])
    rows = service_deviations(World.build(cfg, split="test"))
    assert [r["gd"] for r in rows] == [0, 1, 2]
    assert rows[0]["closest_m"] < 40 and rows[1]["closest_m"] < 40  # reachable GDs are overflown
    assert rows[2]["closest_m"] > 150  # 1.1 km away: out of reach of a 60 s out-and-back flight
    assert all(0 < r["d_dev_m"] < 800 for r in rows)


def test_one_name_for_greedy_on_the_reference_path() -> None:
    """`marl-uav run` lists greedy on the reference path as a heuristic row, `evaluate` and
    `bounds` as a reference point: the same team under the same name in each."""
    from marl_uav.evaluation import heuristic_teams
    from marl_uav.evaluation.bounds import BOUNDS
    from marl_uav.experiments.runner import BOUND_ROWS

    assert "greedy_reference_path" in heuristic_teams() and "greedy_reference_path" in BOUNDS
    assert "greedy_reference_path" in BOUND_ROWS and "reference_greedy" not in heuristic_teams()
