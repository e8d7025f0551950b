"""The code examples in docstrings that a newcomer copies first, run as written."""

from __future__ import annotations

import numpy as np

from agents.base import ComposedTeam
from agents.heuristics import GreedyEntropyRouter, MaxFeasibleRatio, ReferenceFollower
from marl_uav.config import load_scenario
from marl_uav.sim import World, advance, reset


def test_agents_base_composed_team_example_builds_and_acts() -> None:
    # the team of agents/base.py's example (its doctest runs in tests/test_team.py), driven through the sim
    team = ComposedTeam(heading_part=ReferenceFollower(), router=GreedyEntropyRouter(), experts=MaxFeasibleRatio())
    world = World.build(load_scenario(None, ["data.table=synthetic", "gds.count=3", "offload.max_offload=2"]))
    st = reset(world, [0, 1])
    team.reset(0)
    while not world.schedule.is_decision(st.slot):
        advance(world, st, team.heading(world, st, explore=False))
    selected_BK, idx_BK = team.decide(world, st, explore=False)
    assert selected_BK.sum(1).tolist() == [2, 2] and idx_BK.shape == (2, 3)
    theta = team.heading(world, st, explore=False)
    assert theta.shape == (2,) and np.isfinite(theta).all()
