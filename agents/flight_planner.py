"""The flight planner (ours): which of the plain flights (`agents.flight_plans`) a `planned`
heading flies — successive halving over the plans during the first `train.plan.plan_explore`
share of training. Within a round the training episodes fly the live plans round-robin, so the
router and experts learn on each. At the round's end the caller scores every live plan (the
trainer rolls the current team out, without exploration, on common training-split episodes:
`marl_uav.training.flight_planning`), and the better half stays. After the last round the winner
flies every episode. Before any score the leader is the reference path. It is a torch module of
buffers only, so the checkpoint and `policy.pt` hold its state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from agents.flight_plans import FlightPlan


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
