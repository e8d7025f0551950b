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
* `FlightPlanner` — which plan to fly: successive halving over the plans during the first
  `train.plan_explore` share of training. Within a round the training episodes fly the live
  plans round-robin, so the router and experts learn on each. At the round's end the caller
  scores every live plan (the trainer rolls the current team out, without exploration, on
  common training-split episodes: `marl_uav.training.flight_planning`), and the better half
  stays. After the last round the winner flies every episode. Before any score the leader is
  the reference path. It is a torch module of buffers only, so the checkpoint and `policy.pt`
  hold its state.
* `declared_paths(team, b)` — the (B, N, 2) plans a team's heading declares, or None.

Why (docs/results/flight_plans.md): on the trade-off scenario a fixed flight pays (+0.70 for
bayes_foresight), but a DDPG heading never finds it. Its critic has only seen headings near the
duty, so its value of every other heading is extrapolation. A plan scored by flying it needs no
such extrapolation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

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


class FlightPlanner(nn.Module):
    """Successive halving over `plans`, then the winner (module docstring). The caller scores the
    live plans at each round's end (`due`, `close_round`); this class holds no simulator."""

    def __init__(self, plans: Sequence[FlightPlan], explore_episodes: int) -> None:
        super().__init__()
        if not plans:
            raise ValueError("FlightPlanner: needs at least one plan")
        self.plans = tuple(plans)
        x = len(self.plans)
        self.rounds = math.ceil(math.log2(x)) if x > 1 else 0
        if self.rounds and explore_episodes // self.rounds < x:
            raise ValueError(
                f"FlightPlanner: {explore_episodes} exploration episodes over {self.rounds} rounds give the first "
                f"round fewer episodes than its {x} plans; explore longer or use fewer plans"
            )
        self.sums: torch.Tensor
        self.counts: torch.Tensor
        self.scores: torch.Tensor
        self.scored: torch.Tensor
        self.alive: torch.Tensor
        self.round: torch.Tensor
        self.explore: torch.Tensor
        self.register_buffer("sums", torch.zeros(x, dtype=torch.float64))
        self.register_buffer("counts", torch.zeros(x, dtype=torch.int64))
        self.register_buffer("scores", torch.zeros(x, dtype=torch.float64))
        self.register_buffer("scored", torch.zeros(x, dtype=torch.bool))  # (no NaN in a saved policy)
        self.register_buffer("alive", torch.ones(x, dtype=torch.bool))
        self.register_buffer("round", torch.zeros((), dtype=torch.int64))
        self.register_buffer("explore", torch.tensor(int(explore_episodes), dtype=torch.int64))

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.plans)

    def boundary(self, r: int) -> int:
        """The first episode of round r (round `rounds` starts the exploitation)."""
        return r * int(self.explore) // self.rounds if self.rounds else 0

    def live(self) -> np.ndarray:
        """Indices of the plans still in the running."""
        return np.flatnonzero(self.alive.numpy())

    def assign(self, e0: int) -> int:
        """The plan episode e0 flies: round-robin over the live plans within its round (so the
        router and experts train on every live flight), the leader once exploration is over."""
        if self.due(e0):
            raise ValueError(f"FlightPlanner.assign: round {int(self.round)} ended before episode {e0}; close it first")
        if int(self.round) >= self.rounds:
            return self.leader()
        live = self.live()
        return int(live[(e0 - self.boundary(int(self.round))) % len(live)])

    def due(self, done: int) -> bool:
        """Whether the current round's episodes all lie before episode `done` (close it now)."""
        return int(self.round) < self.rounds and done >= self.boundary(int(self.round) + 1)

    def close_round(self, scores: np.ndarray) -> None:
        """End the round with each live plan's score (in `live()` order): the better half stays
        (ties: the lower index)."""
        live = self.live()
        sc = np.asarray(scores, dtype=np.float64)
        if sc.shape != live.shape or not np.all(np.isfinite(sc)):
            raise ValueError(
                f"FlightPlanner.close_round: expected {len(live)} finite scores (one per live plan), got {sc.tolist()}"
            )
        self.scores[torch.as_tensor(live)] = torch.as_tensor(sc)
        self.scored[torch.as_tensor(live)] = True
        order = sorted(range(len(live)), key=lambda i: (-sc[i], live[i]))
        alive = torch.zeros_like(self.alive)
        alive[torch.as_tensor(live[order[: math.ceil(len(live) / 2)]])] = True
        self.alive.copy_(alive)
        self.round += 1

    def record(self, arm: int, returns: np.ndarray) -> None:
        """Add the training returns of episodes plan `arm` flew (reported, not decided on)."""
        r = np.asarray(returns, dtype=np.float64)
        if not np.all(np.isfinite(r)):
            raise ValueError(f"FlightPlanner.record: plan {self.names[arm]}'s returns hold non-finite values")
        self.sums[arm] += float(r.sum())
        self.counts[arm] += int(r.size)

    def leader(self) -> int:
        """The live plan with the best last score (lowest index on ties); before any score, the
        first live plan (the reference path)."""
        live = self.live()
        if not bool(self.scored[torch.as_tensor(live)].any()):
            return int(live[0])
        sc = np.where(self.scored.numpy()[live], self.scores.numpy()[live], -np.inf)
        return int(live[int(np.argmax(sc))])

    def part(self, arm: int | None = None) -> FlightPlan:
        """Plan `arm` (default: the leader)."""
        return self.plans[self.leader() if arm is None else arm]

    def summary(self) -> dict[str, Any]:
        """What metrics.json records: the chosen plan, and per plan its training episodes, their
        mean return, its last score and whether it is live."""
        c, sums, sc, scored = self.counts.numpy(), self.sums.numpy(), self.scores.numpy(), self.scored.numpy()
        return {
            "chosen": self.names[self.leader()],
            "round": int(self.round),
            "rounds": self.rounds,
            "plans": {
                n: {
                    "episodes": int(c[i]),
                    "mean_return": float(sums[i] / c[i]) if c[i] else None,
                    "score": float(sc[i]) if scored[i] else None,
                    "live": bool(self.alive[i]),
                }
                for i, n in enumerate(self.names)
            },
        }
