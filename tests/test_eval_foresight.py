"""The label-free rows: bayes_foresight's fit and decision against an exhaustive optimum on a
hand-built table, bayes_foresight ≤ the genie on the same flight, and the flight search
(d_max honoured, every flight ends at the destination, never below the reference path).
The flight bound and the best fixed flight: tests/test_flight_references.py."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from agents.heuristics import BayesForesightTeam, ExpectedGain, expected_gain_decision, trajectory_capacity
from marl_uav.config import ChannelConfig, OffloadConfig, RewardConfig
from marl_uav.evaluation.bounds import (
    fitted_gain,
    flight_references,
    genie_on_paths,
    reference_points,
)
from marl_uav.evaluation.flight_families import flight_families
from marl_uav.evaluation.metrics import eval_episode_seeds
from marl_uav.evaluation.trajectory_search import SearchConfig, search_flights
from marl_uav.sim import World, reset
from marl_uav.sim.data import Outcomes
from marl_uav.sim.geometry import path_deviation
from marl_uav.sim.offload import max_feasible_ratio_index

from .conftest import small_scenario

# A binding channel: steep path loss and a payload that only nearby GDs carry at the top ratio.
CHANNEL = ChannelConfig(model="log_distance", path_loss_exponent=3.5, ref_distance_m=100.0)
SMALL_SEARCH = SearchConfig(population=12, elites=3, rounds=3)


def _world() -> World:
    cfg = small_scenario(channel=CHANNEL, offload=OffloadConfig(payload_bits=40e6))
    return World.build(cfg, split="test")


def _hand_outcomes() -> Outcomes:
    # 8 samples, options (local, ω1, ω2); two samples per entropy level.
    correct = np.array(
        [
            [1, 1, 1],
            [1, 0, 1],  # t = 0.1: gains (0, −0.5, 0)
            [0, 1, 1],
            [1, 1, 1],  # t = 0.5: gains (0, 0.5, 0.5)
            [0, 0, 1],
            [0, 1, 1],  # t = 0.9: gains (0, 0.5, 1)
            [0, 1, 0],
            [0, 1, 1],  # t = 1.3: gains (0, 1, 0.5)
        ],
        dtype=bool,
    )
    entropy = np.array([0.1, 0.1, 0.5, 0.5, 0.9, 0.9, 1.3, 1.3])
    return Outcomes(ce_SO=np.zeros((8, 3)), correct_SO=correct, entropy_S=entropy, num_classes=3)


def test_expected_gain_fit_on_a_hand_built_table() -> None:
    g = ExpectedGain.fit(_hand_outcomes(), bins=4)
    np.testing.assert_allclose(g.gain_BO, [[0, -0.5, 0], [0, 0.5, 0.5], [0, 0.5, 1.0], [0, 1.0, 0.5]])
    np.testing.assert_allclose(g.gains(np.array([0.1, 0.9, 1.3])), g.gain_BO[[0, 2, 3]])


def _exhaustive_best(gain_KO: np.ndarray, allowed_K: np.ndarray, u: int) -> float:
    """max over subsets of ≤ U GDs and, per GD, a ratio index in 1..allowed of Σ expected gain."""
    k = len(allowed_K)
    best = 0.0
    for size in range(1, u + 1):
        for subset in itertools.combinations(range(k), size):
            choices = [range(1, int(allowed_K[j]) + 1) for j in subset]
            for ratios in itertools.product(*choices):
                best = max(best, sum(gain_KO[j, r] for j, r in zip(subset, ratios)))
    return best


def test_bayes_decision_is_the_exact_expected_gain_optimum_on_a_hand_built_table() -> None:
    g = ExpectedGain.fit(_hand_outcomes(), bins=4)
    rng = np.random.default_rng(0)
    levels = np.array([0.1, 0.5, 0.9, 1.3])
    for _ in range(200):
        k, u = int(rng.integers(2, 6)), int(rng.integers(1, 4))
        u = min(u, k)
        entropy = rng.choice(levels, size=k)
        allowed = rng.integers(0, 3, size=k)
        best, idx = g.best(entropy[None], allowed[None])
        sel = expected_gain_decision(best, u)[0]
        assert sel.sum() <= u and np.all(idx[0][sel] >= 1) and np.all(idx[0][sel] <= allowed[sel])
        value = float(g.gains(entropy)[np.arange(k), idx[0]][sel].sum())
        assert value == pytest.approx(_exhaustive_best(g.gains(entropy), allowed, u))


def test_bayes_team_in_the_sim_is_the_expected_gain_optimum_every_period() -> None:
    w = _world()
    seeds = eval_episode_seeds(5, 6)
    st = reset(w, seeds)
    gain = fitted_gain(w)
    ref = flight_families(w, grid=1).traj_XN2[0]
    cap = trajectory_capacity(w, np.repeat(ref[None], len(seeds), 0))
    team = BayesForesightTeam(gain, cap)
    u = w.cfg.offload.max_offload
    for p in range(w.schedule.num_periods):
        slot = w.schedule.decision_slot(p)
        if slot is None:
            continue
        st.slot = slot
        sel, idx = team.decide(w, st, explore=False)
        allowed = max_feasible_ratio_index(cap[:, p], w.ratios_W, w.cfg.offload.payload_bits)
        t = w.outcomes.entropy_S[st.samples_BPK[:, p]]
        for e in range(len(seeds)):
            gk = gain.gains(t[e])
            got = float(gk[np.arange(w.num_gds), idx[e]][sel[e]].sum())
            assert got == pytest.approx(_exhaustive_best(gk, allowed[e], u))


def test_bayes_foresight_never_beats_the_genie_on_the_same_flight() -> None:
    w = _world()
    b = reference_points(w, episodes=12, seed=4)
    assert np.all(b["bayes_foresight"].accuracy_B <= b["genie_reference_path"].accuracy_B)
    tb = flight_references(w, d_max_m=150.0, episodes=12, seed=4, search=SMALL_SEARCH)["best_found_flight"]
    genie = genie_on_paths(w, tb.trajectories_BN2, list(tb.episode_seeds), 4)
    assert np.all(tb.accuracy_B <= genie.accuracy_B)
    # and on a policy's own flight (here: the searched one), reference_points' own row agrees
    own = reference_points(w, episodes=12, seed=4, policy_trajectories=tb.trajectories_BN2)
    np.testing.assert_array_equal(own["bayes_foresight_policy_path"].accuracy_B, tb.accuracy_B)
    assert np.all(own["bayes_foresight_policy_path"].accuracy_B <= own["genie_policy_path"].accuracy_B)


@pytest.mark.parametrize("d_max", [40.0, 120.0])
def test_flight_search_respects_d_max_and_ends_at_the_destination(d_max: float) -> None:
    w = _world()
    seeds = eval_episode_seeds(2, 5)
    fam = flight_families(w, grid=3)
    res = search_flights(w, fitted_gain(w), seeds, 2, fam, d_max, SMALL_SEARCH)
    traj = res.traj_EN2
    assert np.all(path_deviation(traj, w.ref_xy_N2) <= d_max)
    np.testing.assert_allclose(traj[:, -1], np.broadcast_to(w.end_2, (len(seeds), 2)), atol=1e-9)
    steps = np.linalg.norm(np.diff(traj, axis=1), axis=-1)
    assert np.all(steps <= w.cfg.flight.step_m * (1 + 1e-12))
    np.testing.assert_array_equal(traj[:, 0], np.broadcast_to(w.start_2, (len(seeds), 2)))
    # the reference path is a seed: the search never ends below it
    ref = res.family_best(fam, "reference")
    assert ref is not None and np.all(res.accuracy_E >= ref)


def test_flight_references_fly_within_d_max_in_the_sim() -> None:
    w = _world()
    cfg = dataclasses.replace(w.cfg, reward=RewardConfig(d_max_m=90.0))
    w2 = World.build(cfg, table=w.table, split="test")
    refs = flight_references(w2, episodes=4, seed=1, search=SMALL_SEARCH, flights=flight_families(w2, grid=3))
    for row in ("best_found_flight", "best_fixed_flight_bayes", "best_fixed_flight_greedy"):
        assert refs[row].metrics["d_dev_max"] <= 90.0 + 1e-6 and refs[row].metrics["d_max_m"] == 90.0
    assert refs["d_max_m"] == 90.0
    with pytest.raises(ValueError, match="d_max"):
        flight_references(w2, d_max_m=0.0, episodes=2)
