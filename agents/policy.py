"""A run's acting networks: the `Policy`.

`Policy(uav, inference, relaxation)` holds the UAV actor and the inference actor of a run (None
where the team's part is a heuristic) and how a learned router's ẑ_ξ is relaxed while collecting.
It is what acts and what `policy.pt` stores: `build_team(spec, policy)` builds the team from it,
`frozen()` gives its float32 numpy copies for collecting, `state_dict` / `load_state_dict` are
the policy file's content. The learner (`marl_uav.hdrl.learner.Learner(policy, …)`) trains
these networks in place; it alone owns critics, targets and optimisers, so nothing here needs
them and `load_policy` builds none.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from torch import nn

from agents.equivariant import EquivariantMoE
from agents.flight_planner import FlightPlanner
from agents.networks import InferenceActor, MoEInference, MonolithicInference, NumpyInference, NumpyUAVActor, UAVActor

Relaxation = Literal["softmax", "relaxed_topk"]
"""How a learned router's ẑ_ξ relaxes its U-subset: one K-way softmax (the paper's) or the
successive-softmax relaxed top-U (ours)."""


@dataclass(eq=False)
class Policy:
    """The acting networks of one run (torch modules, trained in place by its learner)."""

    uav: UAVActor | None = None
    """π_UAV, or None where the heading is a heuristic part."""
    inference: InferenceActor | None = None
    """The inference actor (router and experts), or None where both are heuristic parts."""
    relaxation: Relaxation = "softmax"
    """How the collector relaxes a learned router's selection for the critic."""
    plan: FlightPlanner | None = None
    """The flight planner where the heading is `planned` (buffers only: its statistics)."""

    NAMES = ("uav", "inference", "plan")

    def modules(self) -> dict[str, nn.Module]:
        """name → network, for the networks this policy has."""
        return {name: m for name in self.NAMES if (m := getattr(self, name)) is not None}

    def parameters(self) -> list[nn.Parameter]:
        """Every actor parameter (the actor optimiser's), uav first."""
        return [p for m in self.modules().values() for p in m.parameters()]

    def state_dict(self) -> dict[str, Any]:
        """What `policy.pt` holds: each network's state under its name."""
        return {name: m.state_dict() for name, m in self.modules().items()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Load each network from `state[name]` (KeyError: a network the state lacks)."""
        for name, m in self.modules().items():
            m.load_state_dict(state[name])

    def eval(self) -> Policy:
        for m in self.modules().values():
            m.eval()
        return self

    def frozen(self) -> tuple[NumpyUAVActor | None, NumpyInference | None]:
        """(uav, inference) as float32 numpy copies (fast small-batch acting; take them after the
        last update, once per collection)."""
        return frozen_uav(self.uav), frozen_inference(self.inference)


def frozen_uav(actor: UAVActor | NumpyUAVActor | None) -> NumpyUAVActor | None:
    """A numpy copy of a torch UAV actor (a numpy one or None as it is)."""
    return NumpyUAVActor(actor) if isinstance(actor, UAVActor) else actor


def frozen_inference(actor: InferenceActor | NumpyInference | None) -> NumpyInference | None:
    """A numpy copy of a torch inference actor (a numpy one or None as it is)."""
    if isinstance(actor, (MoEInference, MonolithicInference, EquivariantMoE)):
        return NumpyInference(actor)
    return actor
