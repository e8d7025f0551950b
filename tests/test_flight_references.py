"""The flight references (issue 22): the flight bound is above every flight thrown at it, the
search is above every seeded family on every episode, and the best fixed flight is chosen
without reading the test split."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from marl_uav.config import ChannelConfig, GDConfig, OffloadConfig
from marl_uav.evaluation.bounds import (
    FIXED_FLIGHT_SEED_STREAM,
    FIXED_FLIGHT_SPLIT,
    _greedy_on_paths,
    _mean_accuracy_of,
    bayes_on_paths,
    fitted_gain,
    flight_references,
)
from marl_uav.evaluation.flight_bound import closest_reachable, flight_bound
from marl_uav.evaluation.flight_families import Flights, flight_families
from marl_uav.evaluation.metrics import eval_episode_seeds
from marl_uav.evaluation.trajectory_search import (
    SearchConfig,
    expected_gain_of_flights,
    fly,
    reference_headings,
    search_flights,
)
from marl_uav.experiments.config import GridAxis
from marl_uav.experiments.report import FLIGHT_ROWS, refresh_flight_references, write_report
from marl_uav.experiments.runner import run_sweep
from marl_uav.sim import World, reset
from marl_uav.sim.geometry import path_deviation
from marl_uav.sim.rng import child_seeds

from .conftest import small_scenario
from .test_experiments import _exp, fake_load, fake_train

SMALL_SEARCH = SearchConfig(population=8, elites=2, rounds=2)
CHANNELS = {
    "free_space": ChannelConfig(),
    "log_distance": ChannelConfig(model="log_distance", path_loss_exponent=3.5, ref_distance_m=100.0),
    "al_hourani": ChannelConfig(model="al_hourani", environment="urban"),
    "shadowed": ChannelConfig(model="log_distance", path_loss_exponent=3.5, ref_distance_m=100.0, shadowing_db=4.0),
}


def _world(channel: str = "log_distance", k: int = 4, payload: float = 40e6) -> World:
    cfg = small_scenario(channel=CHANNELS[channel], gds=GDConfig(count=k), offload=OffloadConfig(payload_bits=payload))
    return World.build(cfg, split="test")


def _random_flights(world: World, d_max: float, count: int, seed: int) -> np.ndarray:
    """Feasible flights from random walks around the reference headings (kept if d_dev ≤ d_max)."""
    rng = np.random.default_rng(seed)
    ref = world.ref_xy_N2
    base = reference_headings(world, flight_families(world, grid=1).traj_XN2[0])  # the follower's
    out = []
    for spread in (0.1, 0.3, 0.6, 1.0, 2.0):
        for walk in (False, True):
            noise = rng.normal(0.0, spread, (count, len(base)))
            theta = base[None] + (np.cumsum(noise, axis=1) * 0.3 if walk else noise)
            traj = fly(world, theta)
            out.append(traj[path_deviation(traj, ref) <= d_max])
    return np.concatenate(out)


def _every_flight(world: World, d_max: float, seeds: list[int]) -> np.ndarray:
    """(F, N, 2): the families within d_max, random feasible flights and the search's flights."""
    fam = flight_families(world, grid=4)
    ok = fam.traj_XN2[path_deviation(fam.traj_XN2, world.ref_xy_N2) <= d_max]
    found = search_flights(world, fitted_gain(world), seeds, 1, fam, d_max, SMALL_SEARCH).traj_EN2
    return np.concatenate([ok, _random_flights(world, d_max, 24, 7), found])


@pytest.mark.slow
@pytest.mark.parametrize(
    ("channel", "k", "d_max"),
    [
        ("log_distance", 4, 40.0),
        ("log_distance", 4, 400.0),
        ("free_space", 3, 120.0),
        ("al_hourani", 5, 120.0),
        ("shadowed", 4, 200.0),
    ],
)
def test_flight_bound_is_above_every_flight_thrown_at_it(channel: str, k: int, d_max: float) -> None:
    # free space at the default payload never binds; a large payload makes it bind
    w = _world(channel, k, payload=400e6 if channel == "free_space" else 40e6)
    seeds = eval_episode_seeds(3, 4)
    st = reset(w, seeds)
    gain = fitted_gain(w)
    fb = flight_bound(w, gain, st.samples_BPK, d_max, st.shadow_db_BNK)
    flights = _every_flight(w, d_max, seeds)
    assert len(flights) > 20
    ent = w.outcomes.entropy_S[st.samples_BPK]
    for f in flights:
        many = np.repeat(f[None], len(seeds), axis=0)
        acc = bayes_on_paths(w, many, seeds, 1, gain).accuracy_B
        assert np.all(acc <= fb.accuracy_E + 1e-12)
        eg = expected_gain_of_flights(w, gain, ent, many, st.shadow_db_BNK)
        assert np.all(eg <= fb.expected_gain_E + 1e-9)
    # the bound is a bound, not a constant: a larger d_max never lowers it, and it is above the
    # reference path by something (the channel binds in these worlds)
    wider = flight_bound(w, gain, st.samples_BPK, 2 * d_max, st.shadow_db_BNK)
    assert np.all(wider.accuracy_E >= fb.accuracy_E) and np.all(wider.capacity_EPK >= fb.capacity_EPK)


@pytest.mark.parametrize("d_max", [30.0, 300.0])
def test_no_feasible_flight_comes_closer_to_a_gd_than_the_relaxation_says(d_max: float) -> None:
    w = _world("log_distance", 4)
    closest = closest_reachable(w, d_max)
    flights = np.concatenate([_random_flights(w, d_max, 40, 2), flight_families(w, grid=5).traj_XN2])
    flights = flights[path_deviation(flights, w.ref_xy_N2) <= d_max]
    d = np.linalg.norm(flights[:, :, None, :] - w.gd_xy_K2[None, None], axis=-1)  # (F, N, K)
    assert np.all(d >= closest[None] - 1e-9)
    assert closest.min() >= 0.0 and np.all(closest[0] >= np.linalg.norm(w.gd_xy_K2 - w.start_2, axis=1) - 8.0)
    with pytest.raises(ValueError, match="d_max"):
        closest_reachable(w, 0.0)


def test_search_is_above_every_seeded_family_on_every_episode() -> None:
    w = _world("log_distance", 4)
    seeds = eval_episode_seeds(5, 6)
    gain = fitted_gain(w)
    fam = flight_families(w, grid=4)
    d_max = 150.0
    res = search_flights(w, gain, seeds, 2, fam, d_max, SMALL_SEARCH)
    for prefix in ("reference", "probe", "hover", "tour"):
        idx = [i for i in fam.family(prefix) if path_deviation(fam.traj_XN2[i : i + 1], w.ref_xy_N2)[0] <= d_max]
        for i in idx:
            acc = bayes_on_paths(w, np.repeat(fam.traj_XN2[i : i + 1], len(seeds), 0), seeds, 2, gain).accuracy_B
            assert np.all(res.accuracy_E >= acc)
    # the value reported is the value of the flights returned, and they are feasible flights
    np.testing.assert_array_equal(bayes_on_paths(w, res.traj_EN2, seeds, 2, gain).accuracy_B, res.accuracy_E)
    assert np.all(path_deviation(res.traj_EN2, w.ref_xy_N2) <= d_max)
    np.testing.assert_allclose(res.traj_EN2[:, -1], np.broadcast_to(w.end_2, (len(seeds), 2)), atol=1e-9)
    # refinement can only add: the seeds alone are never above the refined search
    alone = search_flights(w, gain, seeds, 2, fam, d_max, dataclasses.replace(SMALL_SEARCH, rounds=0))
    assert np.all(res.accuracy_E >= alone.accuracy_E)
    with pytest.raises(ValueError, match="d_max"):
        search_flights(w, gain, seeds, 2, Flights(("far",), fam.traj_XN2[-1:] + 5000.0), 10.0)


def test_best_fixed_flight_is_chosen_without_the_test_split() -> None:
    cfg = _world("log_distance", 4).cfg
    kw = {"d_max_m": 150.0, "episodes": 6, "seed": 9, "search": SMALL_SEARCH}
    fam = flight_families(World.build(cfg, split="test"), grid=4)
    on_test = flight_references(World.build(cfg, split="test"), flights=fam, **kw)
    on_train = flight_references(World.build(cfg, split="drl_train"), flights=fam, **kw)
    # the choice reads only the validation episodes: the split being evaluated does not move it
    assert on_test["fixed_flight_names"] == on_train["fixed_flight_names"]
    assert on_test["best_fixed_flight_bayes"].metrics["accuracy"] != on_train["best_fixed_flight_bayes"].metrics[
        "accuracy"
    ] or not np.array_equal(
        on_test["best_fixed_flight_bayes"].rollout.samples_BPK, on_train["best_fixed_flight_bayes"].rollout.samples_BPK
    )
    # it is the validation argmax, and the same flight flies every test episode
    val = World.build(cfg, split=FIXED_FLIGHT_SPLIT)
    val_seeds = child_seeds(9, FIXED_FLIGHT_SEED_STREAM, 6)
    ok = np.flatnonzero(path_deviation(fam.traj_XN2, val.ref_xy_N2) <= 150.0)
    gain = fitted_gain(val)

    def bayes(w: World, t: np.ndarray, s: list[int], sd: int):  # type: ignore[no-untyped-def]
        return bayes_on_paths(w, t, s, sd, gain)

    for row, score in (("best_fixed_flight_bayes", bayes), ("best_fixed_flight_greedy", _greedy_on_paths)):
        means = _mean_accuracy_of(val, fam.traj_XN2[ok], val_seeds, 9, score)
        pick = fam.names.index(on_test["fixed_flight_names"][row])
        assert means[list(ok).index(pick)] == means.max()
        traj = on_test[row].trajectories_BN2
        assert np.allclose(traj, traj[:1])
    # the references are ordered as they must be, episode by episode
    bound = on_test["flight_bound"]["accuracy_B"]
    found = on_test["best_found_flight"].accuracy_B
    assert np.all(bound >= found) and "reference" in on_test["families"]
    assert all(np.all(found >= best) for best in on_test["families"].values())
    assert np.all(found >= on_test["best_fixed_flight_bayes"].accuracy_B)


def test_a_committed_report_gets_its_flight_rows_back_without_its_sweep(tmp_path: Path) -> None:
    exp = _exp(
        name="tiny_fig3", seeds=(0,), methods=("gi",), grid=(GridAxis(key="scenario.reward.d_max_m", values=(60.0,)),)
    )
    sweep = tmp_path / "sweep"
    run_sweep(exp, sweep, train_fn=fake_train, load_fn=fake_load, progress=False)
    path = write_report(sweep, tmp_path / "docs")
    fresh = json.loads(path.read_text())
    # make it an old report: the trajectory bound row where the flight rows are
    old = json.loads(path.read_text())
    g = old["groups"][0]
    g["table"]["rows"] = [r for r in g["table"]["rows"] if r["name"] not in FLIGHT_ROWS]
    g["table"]["rows"].append(dict(g["table"]["rows"][-1], name="trajectory_bound"))
    g["markdown"] = (
        "\n".join(ln for ln in g["markdown"].split("\n") if "flight" not in ln) + "\n| *trajectory_bound* | 1 |"
    )
    g["trajectory_bound"] = {"accuracy": 0.1}
    del g["flight_references"]
    path.write_text(json.dumps(old))
    refresh_flight_references(path, sweep / "experiment.yaml", cache_path=tmp_path / "cache.json")
    back = json.loads(path.read_text())
    assert "trajectory_bound" not in back["groups"][0] and "trajectory_bound" not in back["groups"][0]["markdown"]
    # the same rows as the report from the sweep, recomputed from the experiment file alone
    want = {r["name"]: r["cells"]["accuracy"] for r in fresh["groups"][0]["table"]["rows"]}
    got = {r["name"]: r["cells"]["accuracy"] for r in back["groups"][0]["table"]["rows"]}
    assert got == want
    assert (
        back["groups"][0]["flight_references"]["fixed_flights"]
        == fresh["groups"][0]["flight_references"]["fixed_flights"]
    )
    assert "| *best_fixed_flight_greedy* |" in path.with_suffix(".md").read_text()
    with pytest.raises(FileNotFoundError, match="experiment file"):
        refresh_flight_references(path, tmp_path / "missing.yaml")


def test_claims_name_each_flight_reference_beside_a_verdict() -> None:
    from marl_uav.experiments.claims import _headroom

    acc = {
        "greedy_reference_path": 0.80,
        "bayes_foresight": 0.82,
        "best_fixed_flight_bayes": 0.835,
        "best_found_flight": 0.86,
        "flight_bound": 0.89,
    }
    group = {"table": {"rows": [{"name": n, "cells": {"accuracy": {"mean": a}}} for n, a in acc.items()]}}
    assert _headroom(group) == "routing +2.00, fixed flight +1.50, found +4.00, bound +7.00"
    group["flight_references"] = {"expected_accuracy": {"flight_bound": 0.834, "bayes_foresight": 0.823}}
    assert _headroom(group).endswith("bound +7.00, label-free bound +1.10")
    group["table"]["rows"] = group["table"]["rows"][:2]  # a report without the flight rows
    del group["flight_references"]
    assert _headroom(group) == "routing +2.00"


def test_same_seed_same_flight_references() -> None:
    w = _world("log_distance", 4)
    fam = flight_families(w, grid=3)
    kw = {"d_max_m": 120.0, "episodes": 4, "seed": 3, "search": SMALL_SEARCH, "flights": fam}
    a, b = flight_references(w, **kw), flight_references(w, **kw)
    for row in ("best_found_flight", "best_fixed_flight_bayes", "best_fixed_flight_greedy"):
        np.testing.assert_array_equal(a[row].trajectories_BN2, b[row].trajectories_BN2)
        assert a[row].metrics == b[row].metrics
    np.testing.assert_array_equal(a["flight_bound"]["accuracy_B"], b["flight_bound"]["accuracy_B"])
    assert a["fixed_flight_names"] == b["fixed_flight_names"] and a["expected_accuracy"] == b["expected_accuracy"]


def test_bad_flight_reference_input_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from marl_uav.cli import main

    w = _world("log_distance", 4)
    with pytest.raises(ValueError, match="hover grid"):
        flight_families(w, grid=0)
    with pytest.raises(ValueError, match="tour switches"):
        flight_families(w, switches=(1.5,))
    with pytest.raises(ValueError, match="rounds >= 0"):
        SearchConfig(rounds=-1)
    not_a_report = tmp_path / "x.json"
    not_a_report.write_text("{}")
    with pytest.raises(ValueError, match="not a report"):
        refresh_flight_references(not_a_report)
    assert main(["report", "--refresh-flights", str(tmp_path / "missing.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert "--refresh-flights" in err and "missing.json" in err and len(err.splitlines()) == 1
    assert main(["report", "--refresh-flights", str(not_a_report)]) == 2
    assert "not a report" in capsys.readouterr().err
