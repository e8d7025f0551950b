"""Families of plain flights: the seeds of the flight search and the candidates of the best
fixed flight. Every flight is flown by the sim (`rollout`) with `FlyTo`'s heading rule, so the
return rule brings each one home; none depends on the episode.

* `reference` — the duty path (`ReferenceFollower`).
* `probe` — per GD, fly to it and circle over it (`FlyTo` the GD).
* `hover` — fly to a point of a `grid` × `grid` lattice over the area and circle there.
* `tour` — per ordered GD pair and switch slot: `FlyTo` the first GD until the switch slot,
  then `FlyTo` the second.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.base import HeadingPart
from agents.flight_plans import flown_path, plain_flights
from agents.heuristics import FlyTo
from marl_uav.sim import World
from marl_uav.sim.state import BatchState

HOVER_GRID = 11
"""Hover points per side of the area (11 × 11 = 121 flights)."""
TOUR_SWITCHES = (0.25, 0.5)
"""Switch slots of the two-point tours, as fractions of the mission's slots."""


@dataclass
class Tour:
    """`first` until slot `switch`, then `second` (each a `FlyTo`)."""

    first: FlyTo
    second: FlyTo
    switch: int

    def heading(self, world: World, st: BatchState, *, explore: bool) -> np.ndarray:
        part = self.first if st.slot < self.switch else self.second
        return part.heading(world, st, explore=explore)


@dataclass(frozen=True, eq=False)
class Flights:
    """Named flights (X, N, 2): `names[i]` says what flight i is."""

    names: tuple[str, ...]
    traj_XN2: np.ndarray

    def __len__(self) -> int:
        return len(self.names)

    def family(self, prefix: str) -> np.ndarray:
        """Indices of the flights whose name starts with `prefix` (e.g. "hover")."""
        return np.array([i for i, n in enumerate(self.names) if n.startswith(prefix)], dtype=np.int64)


def flight_families(world: World, *, grid: int = HOVER_GRID, switches: tuple[float, ...] = TOUR_SWITCHES) -> Flights:
    """The reference path, the per-GD probes, the hover grid (`agents.flight_plans.plain_flights`)
    and the two-point tours."""
    if grid < 1:
        raise ValueError(f"flight_families: need a hover grid of >= 1 point a side, got {grid}")
    if any(not 0.0 < f < 1.0 for f in switches):
        raise ValueError(f"flight_families: tour switches are fractions of the mission in (0, 1), got {switches}")
    plain = plain_flights(world, grid)
    names = [name for name, _ in plain]
    parts: list[HeadingPart] = [part for _, part in plain]
    gds = [(float(x), float(y)) for x, y in world.gd_xy_K2]
    n = world.num_slots
    for f in switches:
        for i, first in enumerate(gds):
            for j, second in enumerate(gds):
                if i != j:
                    names.append(f"tour:gd{i}->gd{j}@{f:g}")
                    parts.append(Tour(FlyTo(first), FlyTo(second), int(round(f * n))))
    return Flights(tuple(names), np.stack([flown_path(world, p) for p in parts]))
