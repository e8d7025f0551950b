"""Flight plans (ours): the UAV's flight chosen once per episode among plain flights — the option
behind `train.team.heading = planned`.

* `plain_flights(world, grid)` — the reference path, a probe per GD (fly to it and circle over
  it) and a hover over each point of a `grid` × `grid` lattice over the area, as (name, heading
  part) pairs. The flight references' families (`marl_uav.evaluation.flight_families`) are these
  plus the two-point tours.
* `flown_path(world, part)` — the path a heading part that ignores the episode flies (the
  return rule included), flown once in the sim. `within_duty` keeps the plans whose path keeps
  the duty's limit d_dev ≤ d_max (a plan's path, hence its d_dev, is known in advance).
* `FlightPlan` — one plain flight as a heading part that also knows its path
  (`planned_path_N2`), so the UAV can declare it at the episode's start
  (`marl_uav.sim.observe.declare_plan`; with `observation.outlook_of = plan` the outlook columns
  then follow the plan instead of the duty). An open-loop plan is known before it is flown, so
  this stays causal.
* `agents.flight_planner.FlightPlanner` — which plan to fly (successive halving over them, a
  torch module of buffers); apart, so that what flies a plan and the flight references imports
  no torch.
* `declared_paths(team, b)` — the (B, N, 2) plans a team's heading declares, or None.

Why (docs/results/flight_plans.md): on the trade-off scenario a fixed flight pays (+0.70 for
bayes_foresight), but a DDPG heading never finds it. Its critic has only seen headings near the
duty, so its value of every other heading is extrapolation. A plan scored by flying it needs no
such extrapolation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.base import HeadingPart
from agents.heuristics import FlyTo, ReferenceFollower
from marl_uav.sim import World, advance, decide, reset
from marl_uav.sim.geometry import path_deviation
from marl_uav.sim.state import BatchState


def plain_flights(world: World, grid: int) -> list[tuple[str, HeadingPart]]:
    """The reference path, the per-GD probes, then the `grid` × `grid` hover lattice (x-major)."""
    if grid < 1:
        raise ValueError(f"plain_flights: need a hover grid of >= 1 point a side, got {grid}")
    out: list[tuple[str, HeadingPart]] = [("reference", ReferenceFollower())]
    for k, (x, y) in enumerate(world.gd_xy_K2):
        out.append((f"probe:gd{k}", FlyTo((float(x), float(y)))))
    a = world.cfg.area
    for x in np.linspace(a.x_min, a.x_max, grid) if grid > 1 else [(a.x_min + a.x_max) / 2]:
        for y in np.linspace(a.y_min, a.y_max, grid) if grid > 1 else [(a.y_min + a.y_max) / 2]:
            out.append((f"hover:({x:.0f},{y:.0f})", FlyTo((float(x), float(y)))))
    return out


def within_duty(world: World, plans: Sequence[FlightPlan]) -> list[FlightPlan]:
    """The plans whose known path keeps the duty's limit, d_dev ≤ `reward.d_max_m`; the first
    plan (the reference path) is always kept."""
    d_max = world.cfg.reward.d_max_m
    return [
        p for i, p in enumerate(plans) if i == 0 or path_deviation(p.planned_path_N2[None], world.ref_xy_N2)[0] <= d_max
    ]


def flown_path(world: World, part: HeadingPart) -> np.ndarray:
    """(N, 2) the path `part` flies in episode 0 (no uploads decided; a part whose heading reads
    only the UAV's position and the slot flies it in every episode)."""
    st = reset(world, [0])
    k = world.num_gds
    while st.slot < world.num_slots:
        if world.schedule.is_decision(st.slot):
            decide(world, st, np.zeros((1, k), dtype=bool), np.zeros((1, k), dtype=np.int64))
        advance(world, st, np.asarray(part.heading(world, st, explore=False), dtype=np.float64))
    return st.traj_BN2[0].copy()


@dataclass(eq=False)
class FlightPlan:
    """A plain flight that knows its path: flies `part`'s heading rule, declares `planned_path_N2`."""

    name: str
    part: HeadingPart
    planned_path_N2: np.ndarray

    @classmethod
    def of(cls, world: World, name: str, part: HeadingPart) -> FlightPlan:
        return cls(name, part, flown_path(world, part))

    def heading(self, world: World, st: BatchState, *, explore: bool) -> np.ndarray:
        return self.part.heading(world, st, explore=explore)


def declared_paths(team: Any, b: int) -> np.ndarray | None:
    """(B, N, 2) the plans `team` declares for a batch of b episodes (`team.planned_paths(b)`, a
    population's per-member plans, else its heading part's `planned_path_N2`), or None."""
    own = getattr(team, "planned_paths", None)
    if own is not None:
        return own(b)
    path = getattr(getattr(team, "heading_part", None), "planned_path_N2", None)
    return None if path is None else np.repeat(np.asarray(path)[None], b, axis=0)
