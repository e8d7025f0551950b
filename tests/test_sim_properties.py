"""Property tests of the simulator (hypothesis): arrival for any heading sequence, d_dev, top-U
with ties, data streams."""

from __future__ import annotations

import dataclasses

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from marl_uav.config import FlightConfig, TimingConfig
from marl_uav.sim import World, advance, reset
from marl_uav.sim.data import gd_pools
from marl_uav.sim.geometry import path_deviation
from marl_uav.sim.mobility import step_positions
from marl_uav.sim.offload import max_feasible_ratio_index, top_u

from .conftest import small_scenario

_WORLD = World.build(small_scenario())
headings = st.floats(min_value=-np.pi, max_value=np.pi, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(st.lists(headings, min_size=48, max_size=48))
def test_uav_ends_exactly_at_the_destination_for_any_headings(seq: list[float]) -> None:
    st_ = reset(_WORLD, [0])
    for theta in seq:
        advance(_WORLD, st_, np.array([theta]))
    traj = st_.traj_BN2[0]
    assert traj[-1].tolist() == list(_WORLD.end_2)
    moves = np.linalg.norm(np.diff(traj, axis=0), axis=1)
    assert np.all(moves <= _WORLD.cfg.flight.step_m * (1 + 1e-9))


@settings(max_examples=100, deadline=None)
@given(
    n_slots=st.integers(min_value=2, max_value=40),
    end=st.tuples(st.floats(-400, 400), st.floats(-400, 400)),
    data=st.data(),
)
def test_arrival_holds_for_other_missions_and_endpoints(
    n_slots: int, end: tuple[float, float], data: st.DataObject
) -> None:
    step = 37.5
    reach = step * (n_slots - 1)
    if np.hypot(*end) > reach:
        end = (end[0] * reach / np.hypot(*end) * 0.999, end[1] * reach / np.hypot(*end) * 0.999)
    end_2 = np.asarray(end)
    q = np.zeros((1, 2))
    seq = data.draw(st.lists(headings, min_size=n_slots - 1, max_size=n_slots - 1))
    for n, theta in enumerate(seq):
        q, _ = step_positions(q, np.array([theta]), n, num_slots=n_slots, step_m=step, end_2=end_2)
    assert q[0].tolist() == end_2.tolist()


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)), min_size=1, max_size=30))
def test_path_deviation_is_the_rms_distance(points: list[tuple[float, float]]) -> None:
    traj = np.asarray(points)[None]
    ref = np.zeros((len(points), 2))
    d = path_deviation(traj, ref)[0]
    expected = np.sqrt(np.mean([x * x + y * y for x, y in points]))
    assert np.isclose(d, expected, rtol=1e-9, atol=1e-9)
    assert d <= np.max(np.hypot(*np.asarray(points).T)) + 1e-9


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(-3, 3), min_size=1, max_size=12), st.integers(1, 12))
def test_top_u_selects_exactly_u_largest_with_ties_by_index(scores: list[int], u: int) -> None:
    k = len(scores)
    u = min(u, k)
    s = np.asarray(scores, dtype=float)[None]
    sel = top_u(s, u)[0]
    assert sel.sum() == u
    chosen, rest = s[0, sel], s[0, ~sel]
    if len(rest):
        assert chosen.min() >= rest.max()
        # ties at the boundary go to the lower index
        boundary = chosen.min()
        tied = np.flatnonzero(s[0] == boundary)
        picked = [i for i in tied if sel[i]]
        assert picked == sorted(tied)[: len(picked)]


@settings(max_examples=100, deadline=None)
@given(st.floats(0, 5e7))
def test_max_feasible_ratio_is_the_largest_that_fits(capacity: float) -> None:
    ratios = np.array([0.0, 0.2, 0.4, 0.55])
    idx = int(max_feasible_ratio_index(np.array([capacity]), ratios, 40e6)[0])
    assert ratios[idx] * 40e6 <= capacity
    if idx + 1 < len(ratios):
        assert ratios[idx + 1] * 40e6 > capacity


def test_iid_pools_partition_the_split_and_non_iid_pools_sort_by_entropy() -> None:
    ent = _WORLD.outcomes.entropy_S
    pools = gd_pools(ent, 4, "iid", seed=0)
    allidx = np.sort(np.concatenate(pools))
    np.testing.assert_array_equal(allidx, np.arange(len(ent)))
    assert max(len(p) for p in pools) - min(len(p) for p in pools) <= 1
    hard = gd_pools(ent, 4, "non_iid", seed=0)
    for a, b in zip(hard, hard[1:]):
        assert ent[a].min() >= ent[b].max()


def test_other_sizes_run_end_to_end() -> None:
    for k, u, ns, nl, n in [(3, 2, 4, 1, 48), (5, 1, 5, 2, 48), (16, 8, 4, 1, 20)]:
        from marl_uav.config import GDConfig, OffloadConfig

        cfg = small_scenario(
            gds=GDConfig(count=k),
            offload=OffloadConfig(max_offload=u),
            timing=TimingConfig(n_sync=ns, n_local=nl),
            flight=dataclasses.replace(FlightConfig(), num_slots=n),
        )
        world = World.build(cfg)
        s = reset(world, [1, 2, 3])
        rng = np.random.default_rng(0)
        total = np.zeros(3)
        from marl_uav.sim import decide

        while s.slot < world.num_slots:
            if world.schedule.is_decision(s.slot):
                decide(world, s, top_u(rng.random((3, k)), u), rng.integers(0, 4, (3, k)))
            total += advance(world, s, rng.uniform(-3, 3, 3)).reward_B
        assert np.all(total < 0) and np.all(s.traj_BN2[:, -1] == world.end_2)
