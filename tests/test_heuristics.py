"""Heuristic parts and the genie (agents.heuristics): hand-checked decisions, seeding, paths."""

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
    TrajectoryReplay,
    current_entropies,
    trajectory_capacity,
)
from marl_uav.config import load_scenario
from marl_uav.logits.table import LogitSplit, LogitTable
from marl_uav.sim import World, advance, decide, reset
from marl_uav.sim.geometry import path_deviation

SMALL = [
    "data.table=synthetic",
    "data.synthetic_samples=300",
    "gds.count=5",
    "offload.max_offload=2",
    "timing.n_sync=5",
    "timing.n_local=2",
]


def _world(extra: list[str] | None = None, **kw: object) -> World:
    return World.build(load_scenario(None, SMALL + list(extra or [])), split="test", **kw)  # type: ignore[arg-type]


def _fly(world: World, team: object, seeds: list[int]) -> np.ndarray:
    st = reset(world, seeds)
    while st.slot < world.num_slots:
        if world.schedule.is_decision(st.slot):
            decide(world, st, *team.decide(world, st, explore=False))  # type: ignore[attr-defined]
        advance(world, st, team.heading(world, st, explore=False))  # type: ignore[attr-defined]
    return st.traj_BN2


def test_reference_follower_stays_close_to_the_reference_path() -> None:
    world = World.build(load_scenario(None, ["data.table=synthetic", "data.synthetic_samples=100"]))
    ref = world.ref_xy_N2
    team = ComposedTeam(ReferenceFollower(), GreedyEntropyRouter(), LocalOnly())
    traj = _fly(world, team, [0, 1, 2])
    d = path_deviation(traj, ref)
    # v·Δt = 37.5 m vs ~26.4 m between checkpoints: ~13 m sideways zig-zag is the price.
    assert np.all(d < 16.0), d
    assert np.all(np.linalg.norm(traj - ref, axis=-1).max(axis=1) < 40.0)
    greedy = path_deviation(
        _fly(world, ComposedTeam(ReferenceFollower(lookahead=False), GreedyEntropyRouter(), LocalOnly()), [0]), ref
    )
    assert d[0] < greedy[0] < 25.0
    np.testing.assert_allclose(traj[:, -1], 0.0, atol=1e-9)


def test_greedy_router_scores_are_the_current_entropies() -> None:
    world = _world()
    st = reset(world, [3, 4])
    while not world.schedule.is_decision(st.slot):
        advance(world, st, np.zeros(2))
    s = GreedyEntropyRouter().scores(world, st, explore=False)
    period = world.schedule.period_of(st.slot)
    np.testing.assert_array_equal(s, world.outcomes.entropy_S[st.samples_BPK[:, period]])
    np.testing.assert_array_equal(s, current_entropies(world, st))
    sel, _ = ComposedTeam(ReferenceFollower(), GreedyEntropyRouter(), LocalOnly()).decide(world, st, explore=False)
    for b in range(2):
        top = set(np.argsort(-s[b], kind="stable")[:2])
        assert set(np.flatnonzero(sel[b])) == top


def test_max_feasible_ratio_on_hand_computed_rates() -> None:
    # GDs at known horizontal distances from the start (0, 0); the UAV is there at slot n_local.
    gds = "[[0.0, 0.0], [300.0, 0.0], [0.0, 700.0], [-450.0, 100.0], [200.0, 950.0]]"
    world = _world([f"gds.positions={gds}"])
    cfg = world.cfg
    st = reset(world, [0])
    while not world.schedule.is_decision(st.slot):
        advance(world, st, np.zeros(1))
    # By hand: γ = λ p / (σ² d²) with λ = 1e-5, p = 1e-2 W, σ² = 1e-14 W; r = B log2(1 + γ).
    q = st.q_B2[0]
    horiz = np.linalg.norm(np.array(cfg.gds.positions) - q, axis=1)
    d2 = horiz**2 + 100.0**2
    rate = 1e6 * np.log2(1.0 + 1e-5 * 1e-2 / 1e-14 / d2)
    window = cfg.timing.n_sync - cfg.timing.n_local  # 3 slots
    cap = rate * window * cfg.flight.slot_s
    expected = [max(i for i, w in enumerate(cfg.offload.ratios) if w * 40e6 <= c) for c in cap]
    got = MaxFeasibleRatio().ratio_indices(world, st, np.ones((1, 5), dtype=bool), explore=False)[0]
    assert list(got) == expected
    assert len(set(expected)) >= 3, expected  # the geometry spans several answers


def test_fixed_and_local_only_experts() -> None:
    world = _world()
    st = reset(world, [0, 1, 2])
    sel = np.ones((3, 5), dtype=bool)
    assert np.all(LocalOnly().ratio_indices(world, st, sel, explore=False) == 0)
    assert np.all(FixedRatio(-1).ratio_indices(world, st, sel, explore=False) == 3)
    with pytest.raises(ValueError, match="FixedRatio.index"):
        FixedRatio(4).ratio_indices(world, st, sel, explore=False)


def test_random_parts_are_seeded() -> None:
    world = _world()

    def actions(seed: int) -> list[np.ndarray]:
        parts = (RandomHeading(), RandomRouter(), RandomExperts())
        for p in parts:
            p.reset(seed)
        st = reset(world, [0, 1, 2])
        sel = np.ones((3, 5), dtype=bool)
        return [
            parts[0].heading(world, st, explore=True),
            parts[1].scores(world, st, explore=True),
            parts[2].ratio_indices(world, st, sel, explore=True),
            parts[0].heading(world, st, explore=True),
        ]

    a, b, c = actions(7), actions(7), actions(8)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0]) and not np.array_equal(a[1], c[1])
    assert not np.array_equal(a[0], a[3])  # the stream advances
    assert np.all(np.abs(a[0]) <= np.pi) and a[2].min() >= 0 and a[2].max() < 4


def test_trajectory_replay_reproduces_random_flights() -> None:
    world = _world()
    seeds = list(range(6))
    rec = _fly(world, ComposedTeam(RandomHeading(seed=3), RandomRouter(), LocalOnly()), seeds)
    again = _fly(world, ComposedTeam(TrajectoryReplay(rec), RandomRouter(), LocalOnly()), seeds)
    np.testing.assert_allclose(again, rec, atol=1e-6)
    with pytest.raises(ValueError, match="trajectories_BN2"):
        TrajectoryReplay(np.zeros((2, 3)))


def _hand_table() -> LogitTable:
    """4 samples, 3 classes, Ω∖{0} = (0.2, 0.4, 0.55); label 0 for all. Rows: options local, 0.2, 0.4, 0.55."""
    good, bad, meh = [0.8, 0.1, 0.1], [0.1, 0.8, 0.1], [0.6, 0.3, 0.1]
    opts = [
        [bad, bad, good, good],  # s0: local wrong, fixed at ω=0.4 and 0.55 (equal CE: the smaller ratio wins)
        [bad, bad, bad, meh],  # s1: only max ω fixes it
        [meh, good, meh, meh],  # s2: right locally; 0.2 lowers the CE
        [good, bad, bad, bad],  # s3: right locally, every upload hurts
    ]
    p = np.array(opts, dtype=np.float32)
    split = LogitSplit(labels_S=np.zeros(4, dtype=np.int64), p_local_SC=p[:, 0], p_uav_SRC=p[:, 1:])
    return LogitTable(ratios=(0.2, 0.4, 0.55), splits={"test": split, "drl_train": split})


def test_genie_picks_the_most_correct_answers_then_the_lowest_ce() -> None:
    world = World.build(
        load_scenario(None, ["gds.count=4", "offload.max_offload=2"]), table=_hand_table(), split="test"
    )
    st = reset(world, [0, 1])
    while not world.schedule.is_decision(st.slot):
        advance(world, st, np.zeros(2))
    p = world.schedule.period_of(st.slot)
    st.samples_BPK[0, p] = [3, 2, 1, 0]
    st.samples_BPK[1, p] = [3, 3, 2, 2]
    sel, idx = GenieTeam().decide(world, st, explore=False)
    # Episode 0: GDs 2 and 3 gain a correct answer (s1 only at ω=0.55, s0 first at ω=0.4); GD 1 only CE.
    assert sel[0].tolist() == [False, False, True, True]
    assert idx[0].tolist() == [0, 0, 3, 2]
    # Episode 1: no correctness to gain; GDs 2, 3 lower their CE at ω=0.2; GDs 0, 1 do not offload.
    assert sel[1].tolist() == [False, False, True, True]
    assert idx[1].tolist() == [0, 0, 1, 1]
    # Restricted to ω ≤ 0.2 (capacity of 0.3·D): episode 0 cannot fix s0 or s1, only s2's CE.
    cap = np.full((2, world.schedule.num_periods, 4), 0.3 * world.cfg.offload.payload_bits)
    sel_r, idx_r = GenieTeam(capacity_BPK=cap).decide(world, st, explore=False)
    assert sel_r[0].tolist() == [False, True, False, False] and idx_r[0].tolist() == [0, 1, 0, 0]
    # Zero capacity: nobody offloads.
    sel_0, _ = GenieTeam(capacity_BPK=np.zeros_like(cap)).decide(world, st, explore=False)
    assert not sel_0.any()


def test_trajectory_capacity_matches_the_sims_delivered_bits() -> None:
    world = _world()
    st = reset(world, [0, 1])
    team = ComposedTeam(RandomHeading(seed=1), RandomRouter(), LocalOnly())
    delivered = []
    while st.slot < world.num_slots:
        if world.schedule.is_decision(st.slot):
            decide(world, st, *team.decide(world, st, explore=False))
        if world.schedule.is_period_end_N[st.slot]:
            before = st.delivered_BK.copy()
            res = advance(world, st, team.heading(world, st, explore=False))
            delivered.append(
                before + (res.rate_BK * world.cfg.flight.slot_s if world.schedule.in_window_N[res.slot] else 0.0)
            )
        else:
            advance(world, st, team.heading(world, st, explore=False))
    cap = trajectory_capacity(world, st.traj_BN2)
    np.testing.assert_allclose(cap, np.stack(delivered, axis=1), rtol=1e-12)


# -- AEC adapters -----------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["gi_random_flight", "greedy_reference_path", "genie"])
def test_aec_env_driven_by_parts_matches_the_batched_sim(kind: str) -> None:
    import marl_uav
    from agents.aec import run_aec_episode, team_agents
    from marl_uav.evaluation.rollout import rollout

    cfg = load_scenario(None, SMALL)
    env = marl_uav.env(scenario=cfg, split="test")
    world = env.unwrapped.world

    def make() -> object:
        if kind == "gi_random_flight":
            return ComposedTeam(RandomHeading(), GreedyEntropyRouter(), MaxFeasibleRatio())
        if kind == "greedy_reference_path":
            return ComposedTeam(ReferenceFollower(), GreedyEntropyRouter(), MaxFeasibleRatio())
        return GenieTeam()

    for seed in (11, 12):
        aec_team = make()
        ep = run_aec_episode(env, team_agents(env, aec_team), seed)  # type: ignore[arg-type]
        batched = make()
        batched.reset(seed)  # type: ignore[attr-defined]
        ro = rollout(world, batched, [seed])  # type: ignore[arg-type]
        assert len(ep.slots) == world.num_slots
        np.testing.assert_array_equal(ep.trajectory_N2, ro.traj_BN2[0])
        np.testing.assert_array_equal(ep.rewards_N, ro.reward_BN[0])
        assert ep.total_reward == pytest.approx(ro.reward_BN[0].sum())
        ends = [s for s in ep.slots if world.schedule.is_period_end_N[s["slot"]]]
        np.testing.assert_array_equal(np.stack([s["correct"] for s in ends]), ro.correct_BPK[0])
        np.testing.assert_array_equal(np.stack([s["upload_ok"] for s in ends]), ro.upload_ok_BPK[0])
        np.testing.assert_array_equal(np.stack([s["offloaded"] for s in ends]), ro.offloaded_BPK[0])
        if kind != "greedy_reference_path":
            assert ro.offloaded_BPK.any()


def test_run_aec_episode_names_missing_agents() -> None:
    import marl_uav
    from agents.aec import PartAgent, run_aec_episode

    env = marl_uav.env(scenario=load_scenario(None, SMALL))
    with pytest.raises(ValueError, match="expert_0"):
        run_aec_episode(env, {"uav": PartAgent(env, "uav", ReferenceFollower())}, 0)
    with pytest.raises(ValueError, match="agent_id"):
        PartAgent(env, "pilot", ReferenceFollower())
    with pytest.raises(ValueError, match="scores"):
        PartAgent(env, "router", ReferenceFollower())
