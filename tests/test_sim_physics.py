"""Hand-worked physics: unit conversions, rates at known distances, straight flight under the
return rule, the schedule, an upload exactly at the capacity boundary, reward terms."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from marl_uav.config import (
    ChannelConfig,
    ConfigError,
    DataConfig,
    FlightConfig,
    GDConfig,
    OffloadConfig,
    RewardConfig,
    ScenarioConfig,
    TimingConfig,
    db_to_linear,
    dbm_to_watt,
)
from marl_uav.logits.synthetic import synthetic_table
from marl_uav.sim import World, advance, decide, reset
from marl_uav.sim.channel import rates
from marl_uav.sim.core import local_inference_reward
from marl_uav.sim.data import Outcomes, expected_correct
from marl_uav.sim.feasibility import feasible_share, period_capacity
from marl_uav.sim.geometry import path_deviation, path_length, reference_path, reference_polyline
from marl_uav.sim.schedule import Schedule

from .conftest import small_scenario


def test_db_conversions_match_the_paper_values() -> None:
    assert db_to_linear(-50.0) == pytest.approx(1e-5)
    assert dbm_to_watt(10.0) == pytest.approx(0.01)
    assert dbm_to_watt(-110.0) == pytest.approx(1e-14)
    ch = ChannelConfig()
    assert ch.snr_at_1m == pytest.approx(1e-5 * 0.01 / 1e-14)  # = 1e7


@pytest.mark.parametrize(
    ("horizontal_m", "expected_bps"),
    [
        (0.0, 1e6 * math.log2(1 + 1e7 / 100.0**2)),  # straight above: γ = 1000
        (300.0, 1e6 * math.log2(1 + 1e7 / (300.0**2 + 100.0**2))),  # γ = 100
        (1000.0, 1e6 * math.log2(1 + 1e7 / (1000.0**2 + 100.0**2))),
    ],
)
def test_rate_at_known_distances(horizontal_m: float, expected_bps: float) -> None:
    gd = np.array([[10.0, 20.0]])
    q = np.array([[10.0 + horizontal_m, 20.0]])
    r = rates(q, gd, 100.0, ChannelConfig())
    assert r.shape == (1, 1)
    assert r[0, 0] == pytest.approx(expected_bps, rel=1e-12)


def test_rate_falls_with_distance_and_scales_with_bandwidth() -> None:
    gd = np.zeros((1, 2))
    q = np.array([[0.0, 0.0], [200.0, 0.0], [800.0, 0.0]])
    r = rates(q, gd, 100.0, ChannelConfig())[:, 0]
    assert r[0] > r[1] > r[2]
    r2 = rates(q, gd, 100.0, ChannelConfig(bandwidth_hz=2e6))[:, 0]
    np.testing.assert_allclose(r2, 2 * r)


def _fly(world: World, headings_N: np.ndarray) -> np.ndarray:
    st = reset(world, [0])
    for n in range(world.num_slots):
        advance(world, st, np.array([headings_N[n]]))
    return st.traj_BN2[0]


def test_straight_east_flight_turns_back_by_the_return_rule() -> None:
    world = World.build(small_scenario())
    n_slots, step = world.num_slots, world.cfg.flight.step_m
    assert (n_slots, step) == (48, 37.5)
    traj = _fly(world, np.zeros(n_slots))
    # Out east while the tentative position still leaves time to return: slots 0..23.
    turn = 23  # first n with N − 2 − n ≤ n + 1
    np.testing.assert_allclose(traj[: turn + 1, 0], step * np.arange(turn + 1))
    np.testing.assert_allclose(traj[:, 1], 0.0, atol=1e-9)
    # Then straight home, one step per slot, arriving at slot 46 and staying.
    back = traj[turn:, 0]
    np.testing.assert_allclose(back[:24], step * (turn - np.arange(24)))
    assert traj[-1].tolist() == [0.0, 0.0]
    assert traj[-2].tolist() == [0.0, 0.0]


def test_each_move_is_one_step_long_until_arrival() -> None:
    world = World.build(small_scenario())
    rng = np.random.default_rng(5)
    traj = _fly(world, rng.uniform(-np.pi, np.pi, world.num_slots))
    moves = np.linalg.norm(np.diff(traj, axis=0), axis=1)
    step = world.cfg.flight.step_m
    assert np.all(moves <= step * (1 + 1e-9))
    arrived = np.flatnonzero(np.all(traj == world.end_2, axis=1))
    first_arrival = arrived[arrived > 0].min()
    np.testing.assert_allclose(moves[: first_arrival - 1], step)


def test_reference_path_starts_and_ends_at_the_mission_points_on_uniform_arc_length() -> None:
    cfg = small_scenario()
    ref = reference_path(cfg)
    assert ref.shape == (48, 2)
    assert ref[0].tolist() == [0.0, 0.0] and ref[-1].tolist() == [0.0, 0.0]
    # start → (0,150) → full loop of radius 150 → back: 150 + 2π·150 + 150 m.
    total = 300 + 2 * math.pi * 150
    gaps = np.linalg.norm(np.diff(ref, axis=0), axis=1)
    # Checkpoints are equally spaced in arc length: chords ≈ total / 47 (chords on the circle
    # are a hair shorter than the arc; the two that cut the 90° corners onto the loop, shorter).
    assert np.all(gaps <= total / 47 * (1 + 1e-9))
    assert np.sum(np.abs(gaps / (total / 47) - 1) < 2e-3) == 45
    on_loop = ref[6:42]
    np.testing.assert_allclose(np.linalg.norm(on_loop - [0.0, 300.0], axis=1), 150.0, atol=0.05)
    assert path_length(reference_polyline(cfg)) == pytest.approx(total, rel=1e-5)
    _assert_uniform_arc_length(reference_polyline(cfg), ref)


def _assert_uniform_arc_length(poly: np.ndarray, ref: np.ndarray) -> None:
    """Each checkpoint i lies at arc length i·L/(N−1) along the route (walked independently)."""
    seg = np.linalg.norm(np.diff(poly, axis=0), axis=1)
    total = seg.sum()
    for i, point in enumerate(ref):
        s = i * total / (len(ref) - 1)
        j = min(int(np.searchsorted(np.cumsum(seg), s)), len(seg) - 1)
        before = seg[:j].sum()
        frac = 0.0 if seg[j] == 0 else (s - before) / seg[j]
        expected = poly[j] + frac * (poly[j + 1] - poly[j])
        np.testing.assert_allclose(point, expected, atol=1e-6)


def test_waypoint_route_visits_the_waypoints_in_order() -> None:
    from marl_uav.config import PathConfig

    cfg = small_scenario(path=PathConfig(kind="waypoints", waypoints=((0.0, 450.0), (300.0, 450.0))))
    ref = reference_path(cfg)
    poly = reference_polyline(cfg)
    np.testing.assert_array_equal(poly, [[0, 0], [0, 450], [300, 450], [0, 0]])
    assert path_length(poly) == pytest.approx(450 + 300 + math.hypot(300, 450))
    _assert_uniform_arc_length(poly, ref)


def test_schedule_of_the_paper_and_a_truncated_last_period() -> None:
    s = Schedule(num_slots=48, n_sync=4, n_local=1, num_gds=4)
    assert s.num_periods == 12
    assert np.flatnonzero(s.is_decision_N).tolist() == list(range(1, 48, 4))
    assert np.flatnonzero(s.is_period_end_N).tolist() == list(range(3, 48, 4))
    assert list(s.window_slots(0)) == [1, 2, 3]
    t = Schedule(num_slots=10, n_sync=4, n_local=2, num_gds=3)
    assert t.num_periods == 3
    assert [t.decision_slot(p) for p in range(3)] == [2, 6, None]
    assert np.flatnonzero(t.is_period_end_N).tolist() == [3, 7, 9]
    assert list(t.window_slots(2)) == []
    assert t.turn_order(2, np.array([True, False, True])) == ["router", "expert_0", "expert_2", "uav"]
    assert t.turn_order(3) == ["uav"]


def _boundary_world(payload_bits: float) -> World:
    cfg = ScenarioConfig(
        gds=GDConfig(count=2, positions=((100.0, 50.0), (-200.0, 400.0))),
        offload=OffloadConfig(max_offload=1, ratios=(0.0, 0.5), payload_bits=payload_bits),
        data=DataConfig(table="synthetic"),
    )
    return World.build(cfg, table=synthetic_table(ratios=(0.5,), samples_per_split=50))


def _first_period_upload(world: World) -> bool:
    st = reset(world, [3])
    theta = np.array([0.3])
    advance(world, st, theta)  # slot 0: local inference
    decide(world, st, np.array([[True, False]]), np.array([[1, 0]]))
    for _ in range(3):
        res = advance(world, st, theta)
    assert res.period_end and res.offloaded_BK[0].tolist() == [True, False]
    return bool(res.upload_ok_BK[0, 0])


def test_upload_exactly_at_the_capacity_boundary_succeeds_and_one_bit_more_fails() -> None:
    probe = _boundary_world(1e6)
    # The positions flown do not depend on the payload: compute the window's capacity.
    st = reset(probe, [3])
    for _ in range(4):
        advance(probe, st, np.array([0.3]))
    capacity = period_capacity(probe, st.traj_BN2)[0, 0, 0]
    exact = capacity / 0.5  # ω·D == capacity exactly (0.5 is a power of two)
    assert 0.5 * exact == capacity
    assert _first_period_upload(_boundary_world(exact)) is True
    assert _first_period_upload(_boundary_world(np.nextafter(exact, np.inf))) is False


def test_reward_terms_at_a_period_end() -> None:
    world = World.build(small_scenario(reward=RewardConfig(deviation_weight=0.5)))
    st = reset(world, [11])
    for _ in range(3):
        res = advance(world, st, np.array([1.0]))
        assert not res.period_end and res.reward_inference_B[0] == 0.0
    res = advance(world, st, np.array([1.0]))  # slot 3 ends period 0; nobody offloaded
    assert res.period_end
    samples = st.samples_BPK[0, 0]
    expected_ce = world.outcomes.ce_SO[samples, 0]
    np.testing.assert_allclose(res.ce_BK[0], expected_ce)
    assert res.reward_inference_B[0] == pytest.approx(-expected_ce.sum())
    q3 = st.traj_BN2[0, 3]
    dev_m2 = float(np.sum((q3 - world.ref_xy_N2[3]) ** 2))
    assert res.deviation_sq_B[0] == pytest.approx(dev_m2)
    assert res.reward_deviation_B[0] == pytest.approx(-0.5 * dev_m2 / 1e6)
    assert res.reward_B[0] == pytest.approx(res.reward_inference_B[0] + res.reward_deviation_B[0])
    assert res.correct_BK[0].tolist() == world.outcomes.correct_SO[samples, 0].tolist()


def test_errors_reward_counts_the_wrong_answers_and_keeps_the_cross_entropy_column() -> None:
    # reward.inference = errors: a period charges 1 per wrong answer (uploads included); the
    # cross-entropy the metrics read is unchanged, and so is every non-inference term.
    cfg = small_scenario(gds=GDConfig(count=3, positions=((0.0, 20.0), (400.0, 900.0), (-450.0, 950.0))))
    errors = dataclasses.replace(cfg, reward=dataclasses.replace(cfg.reward, inference="errors"))
    runs = {}
    for name, c in (("ce", cfg), ("errors", errors)):
        world = World.build(c)
        st = reset(world, [2, 3])
        advance(world, st, np.full(2, np.pi / 2))
        decide(world, st, np.array([[True, True, False]] * 2), np.array([[1, 3, 0]] * 2))
        out = []
        while st.slot < world.num_slots:
            res = advance(world, st, np.full(2, np.pi / 2))
            if res.period_end:
                local = local_inference_reward(world, st, world.schedule.period_of(res.slot))
                out.append((res, local, st.samples_BPK[:, world.schedule.period_of(res.slot)]))
        runs[name] = (world, out)
    world, out = runs["errors"]
    assert any(r.upload_ok_BK.any() for r, _, _ in out)  # an upload's answer is charged too
    for (r, local, samples), (r_ce, _, _) in zip(out, runs["ce"][1], strict=True):
        wrong = (~r.correct_BK).sum(axis=1)
        np.testing.assert_array_equal(r.reward_inference_B, -wrong.astype(np.float64))
        np.testing.assert_array_equal(local, -(~world.outcomes.correct_SO[samples, 0]).sum(axis=1).astype(np.float64))
        np.testing.assert_array_equal(r.ce_BK, r_ce.ce_BK)  # the same decisions, the same answers
        np.testing.assert_array_equal(r.reward_deviation_B, r_ce.reward_deviation_B)
        np.testing.assert_allclose(r_ce.reward_inference_B, -r_ce.ce_BK.sum(axis=1))


def test_expected_correct_is_the_bin_mean_of_the_fitting_samples() -> None:
    # Two entropy bins (edge at the median): option 1 is right on 1 of the 2 low-entropy
    # fitting samples and on both high-entropy ones.
    fit = Outcomes(
        ce_SO=np.zeros((4, 2)),
        correct_SO=np.array([[1, 1], [0, 0], [0, 1], [1, 1]], dtype=bool),
        entropy_S=np.array([0.1, 0.2, 0.8, 0.9]),
        num_classes=2,
    )
    got = expected_correct(fit, np.array([0.0, 0.15, 0.85, 5.0]), bins=2)
    np.testing.assert_array_equal(got, [[0.5, 0.5], [0.5, 0.5], [0.5, 1.0], [0.5, 1.0]])
    np.testing.assert_array_equal(fit.loss_SO("expected_errors", fit), 1.0 - expected_correct(fit, fit.entropy_S))
    with pytest.raises(ValueError, match="expected_errors needs the outcomes it is fitted on"):
        fit.loss_SO("expected_errors")


def test_expected_errors_reward_is_fitted_on_the_training_split_whatever_split_the_world_reads() -> None:
    cfg = small_scenario()
    cfg = dataclasses.replace(cfg, reward=dataclasses.replace(cfg.reward, inference="expected_errors"))
    train, test = World.build(cfg, split="drl_train"), World.build(cfg, split="test")
    np.testing.assert_array_equal(train.loss_SO, 1.0 - expected_correct(train.outcomes, train.outcomes.entropy_S))
    np.testing.assert_array_equal(test.loss_SO, 1.0 - expected_correct(train.outcomes, test.outcomes.entropy_S))
    st = reset(test, [5])
    while st.slot < test.num_slots:
        res = advance(test, st, np.zeros(1))
        if res.period_end:  # nobody offloads: every answer is the local one
            samples = st.samples_BPK[0, test.schedule.period_of(res.slot)]
            assert res.reward_inference_B[0] == pytest.approx(-test.loss_SO[samples, 0].sum(), abs=0, rel=1e-15)


def test_reward_inference_refuses_an_unknown_loss() -> None:
    msg = "reward.inference: expected cross_entropy, errors or expected_errors, got 'accuracy'"
    with pytest.raises(ConfigError, match=msg):
        RewardConfig(inference="accuracy")  # type: ignore[arg-type]


def test_successful_upload_answers_with_the_uav_model_at_its_ratio() -> None:
    # A GD right under the reference start: the first window surely carries ω = 0.2·D.
    cfg = small_scenario(gds=GDConfig(count=3, positions=((0.0, 20.0), (400.0, 900.0), (-450.0, 950.0))))
    world = World.build(cfg)
    st = reset(world, [2])
    advance(world, st, np.array([np.pi / 2]))
    decide(world, st, np.array([[True, True, False]]), np.array([[1, 3, 2]]))
    assert st.ratio_idx_BK[0].tolist() == [1, 3, 0]  # unselected GD's index is dropped
    for _ in range(3):
        res = advance(world, st, np.array([np.pi / 2]))
    ok = res.upload_ok_BK[0]
    assert ok[0] and not ok[1]  # far GD 1 cannot carry ω = 0.55·40 Mbit from there
    s = st.samples_BPK[0, 0]
    assert res.ce_BK[0, 0] == pytest.approx(world.outcomes.ce_SO[s[0], 1])
    assert res.ce_BK[0, 1] == pytest.approx(world.outcomes.ce_SO[s[1], 0])


def test_path_deviation_is_rms_over_slots() -> None:
    ref = np.zeros((4, 2))
    traj = np.array([[[0.0, 0.0], [3.0, 4.0], [0.0, 0.0], [0.0, 0.0]]])
    assert path_deviation(traj, ref)[0] == pytest.approx(math.sqrt(25 / 4))


def test_default_payload_gives_the_papers_feasibility_regime() -> None:
    """DESIGN §2: along the reference path ω = 0.55 is infeasible for roughly half of the
    (GD, period) pairs, ω = 0.4 for a few, ω = 0.2 for none."""
    world = World.build(ScenarioConfig(data=DataConfig(table="synthetic")))
    share = feasible_share(world)
    assert share[0.2] == 1.0
    assert 0.0 < 1 - share[0.4] <= 0.3
    assert 0.35 <= 1 - share[0.55] <= 0.65


def test_feasibility_capacity_equals_what_the_simulator_delivers() -> None:
    world = World.build(small_scenario())
    st = reset(world, [0])
    rng = np.random.default_rng(1)
    delivered = []
    for n in range(world.num_slots):
        if n in (1, 2, 3) or n in (5, 6, 7):
            pass
        advance(world, st, rng.uniform(-3, 3, 1))
        if n in (2, 6):
            delivered.append(st.delivered_BK[0].copy())
    cap = period_capacity(world, st.traj_BN2)
    # after slots 1..2 of period 0 the sim has delivered two of the three window slots
    r = rates(st.traj_BN2[0, [1, 2]], world.gd_xy_K2, 100.0, world.cfg.channel)
    np.testing.assert_array_equal(delivered[0], (0 + r[0] * 1.25) + r[1] * 1.25)
    assert np.all(cap[0, 0] >= delivered[0])


def test_heading_validation_in_the_simulator() -> None:
    world = World.build(small_scenario())
    st = reset(world, [0])
    with pytest.raises(ValueError, match="finite"):
        advance(world, st, np.array([np.nan]))
    with pytest.raises(ValueError, match="shape"):
        advance(world, st, np.array([0.0, 1.0]))
    with pytest.raises(ValueError, match="not a decision slot"):
        decide(world, st, np.zeros((1, 4), bool), np.zeros((1, 4), int))
    advance(world, st, np.array([0.0]))
    with pytest.raises(ValueError, match="at most U = 2"):
        decide(world, st, np.ones((1, 4), bool), np.zeros((1, 4), int))
    with pytest.raises(ValueError, match="ratio indices"):
        decide(world, st, np.array([[True, False, False, False]]), np.array([[4, 0, 0, 0]]))


def test_same_seed_same_episode_and_different_seeds_differ() -> None:
    world = World.build(small_scenario())
    a, b, c = reset(world, [7]), reset(world, [7]), reset(world, [8])
    np.testing.assert_array_equal(a.samples_BPK, b.samples_BPK)
    assert not np.array_equal(a.samples_BPK, c.samples_BPK)
    batch = reset(world, [7, 8])
    np.testing.assert_array_equal(batch.samples_BPK[1], c.samples_BPK[0])


def test_flight_timing_derived_values() -> None:
    f = FlightConfig()
    assert f.slot_s == 1.25 and f.step_m == 37.5
    t = TimingConfig()
    cfg = dataclasses.replace(small_scenario(), timing=t)
    assert cfg.num_periods == 12
