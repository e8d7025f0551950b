"""The team spec: which part drives each agent group (`uav`, `router`, `expert_k`).

A method is a choice of parts, not a name interpreted in several places: every paper method and
every ablation is one `TeamSpec` (the paper's methods are the presets of
`marl_uav.training.config.PRESETS`). `agents.team.build_team` turns a spec into the parts that act;
nothing else maps part names to classes. Values only (it lives in the run config as `train.team`).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Literal

from marl_uav.schema import ConfigError

Heading = Literal["learned", "reference_follower", "serve_selected", "random"]
Router = Literal["learned", "greedy_entropy", "random"]
Experts = Literal["learned", "max_feasible", "fixed_max", "random"]
InferenceNet = Literal["moe", "monolithic"]
CriticKind = Literal["unified", "decentralised"]


@dataclass(frozen=True, kw_only=True)
class TeamSpec:
    """Which part drives each agent group; at least one learned part means the team trains."""

    heading: Heading = "learned"
    """The `uav` agent: `learned` (the UAV actor π_UAV), `reference_follower` (FT: heads for the
    next reference checkpoint), `serve_selected` (a flying baseline: toward the selected GDs while
    their window is open, else the duty path), `random` (uniform headings, seeded per episode)."""
    router: Router = "learned"
    """The `router` agent: `learned` (the gating network, top-U of its logits), `greedy_entropy`
    (GI: the U GDs with the highest local entropy), `random` (a uniform random U-subset)."""
    experts: Experts = "learned"
    """The `expert_k` agents: `learned` (the K expert networks), `max_feasible` (GI: the largest ω
    the current rate supports over the window), `fixed_max` (always the largest ω), `random`
    (uniform ratio indices)."""
    inference_net: InferenceNet = "moe"
    """The network of the learned router / experts: `moe` (gating + K grouped experts, the
    experts' gradients masked by the selection ξ) or `monolithic` (HDRL: one network emitting all
    offload and ratio logits, no mask; it is the router and the experts at once, so it needs
    router = experts = learned)."""
    critics: CriticKind = "unified"
    """`unified` (one critic Q(o, ã) over the joint action, the paper) or `decentralised` (one
    critic per agent group — uav sees θ, router ẑ_ξ, experts ξ ⊙ ẑ_ω)."""

    def __post_init__(self) -> None:
        if self.inference_net == "monolithic" and not (self.router == "learned" and self.experts == "learned"):
            raise ConfigError(
                "train.team.inference_net: monolithic is one network for the router and the experts at once; "
                f"it needs train.team.router=learned and train.team.experts=learned (got router={self.router}, "
                f"experts={self.experts}); use inference_net=moe to learn only one of them"
            )

    @property
    def learns_heading(self) -> bool:
        return self.heading == "learned"

    @property
    def learns_router(self) -> bool:
        return self.router == "learned"

    @property
    def learns_experts(self) -> bool:
        return self.experts == "learned"

    @property
    def learns_inference(self) -> bool:
        """An inference network exists: the router, the experts, or both are learned."""
        return self.learns_router or self.learns_experts

    @property
    def learns_anything(self) -> bool:
        return self.learns_heading or self.learns_inference

    def describe(self) -> str:
        """`heading=…,router=…,…` of the fields that differ from the all-learned HDRL-MoE team."""
        default = TeamSpec()
        diff = [
            f"{f.name}={getattr(self, f.name)}"
            for f in fields(self)
            if getattr(self, f.name) != getattr(default, f.name)
        ]
        return ",".join(diff) or "hdrl_moe"
