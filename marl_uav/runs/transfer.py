"""Evaluate a trained GD-equivariant policy at another number of GDs, without retraining
(issue 21, item 2): `evaluate_run(run_dir, load=at_gds(16, 8))`.

The equivariant inference actor (`train.actor_arch = equivariant`) has no K-sized layer, so its
weights load into the actor of a K' scenario unchanged; the run's scenario is otherwise kept (the
GD placement is the scenario's own at K'). A learned UAV actor reads ξ and ω of K GDs, so a team
with one does not transfer as a whole: either train with a heuristic heading (FT's reference
follower), or transfer the inference actor alone onto a heuristic heading
(`at_gds(16, 8, heading="reference_follower")`: the learned router and experts of an HDRL-MoE
run, flying the reference path at K').
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from agents.base import TeamPolicy
from agents.policy import Policy
from agents.team import build_team
from marl_uav.schema import ConfigError, apply_overrides, from_dict, to_dict
from marl_uav.training.build import build_policy_for
from marl_uav.training.checkpoint import read_torch_file
from marl_uav.training.config import RunConfig
from marl_uav.runs.evaluate import LoadFn, load_run_dir_config
from marl_uav.training.rundir import POLICY


def transferred_config(cfg: RunConfig, num_gds: int, max_offload: int, heading: str | None = None) -> RunConfig:
    """The run's config at K' = num_gds, U' = max_offload (and with `heading`, that heuristic
    heading in place of the run's); refuses a team that cannot transfer."""
    if not cfg.train.nets.equivariant:
        raise ConfigError(
            f"train.nets.actor_arch: {cfg.train.nets.actor_arch} has K-sized layers; "
            "only equivariant actors run at another K"
        )
    if heading == "learned":
        raise ConfigError("transfer heading: expected a heuristic heading (e.g. reference_follower), got learned")
    if cfg.train.team.learns_heading and heading is None:
        raise ConfigError(
            "train.team.heading: a learned UAV actor reads ξ and ω of K GDs and does not run at another K; "
            "train with a heuristic heading (e.g. reference_follower) or transfer onto one (heading=...)"
        )
    over = [f"scenario.gds.count={num_gds}", f"scenario.offload.max_offload={max_offload}"]
    if heading is not None:
        over.append(f"train.team.heading={heading}")
    return from_dict(RunConfig, apply_overrides(to_dict(cfg), over))


def at_gds(num_gds: int, max_offload: int, heading: str | None = None) -> LoadFn:
    """A `load_policy` replacement for `evaluate_run`: the run's trained inference actor in a
    team at K' = num_gds, U' = max_offload (flying `heading`, if given, instead of the run's)."""

    def load(run_dir: Path) -> tuple[Any, Any]:
        return load_transferred(run_dir, num_gds, max_offload, heading)

    return load


def transferred_policy(
    run_dir: str | Path, num_gds: int, max_offload: int, heading: str | None = None
) -> tuple[RunConfig, Policy]:
    """(config at K', the policy at K' holding the run's final inference weights)."""
    run_dir = Path(run_dir)
    cfg = transferred_config(load_run_dir_config(run_dir), num_gds, max_offload, heading)
    policy, _ = build_policy_for(cfg)
    assert policy.inference is not None  # an equivariant actor is a learned inference actor
    policy.inference.load_state_dict(read_torch_file(run_dir / POLICY, "policy")["inference"])
    return cfg, policy.eval()


def load_transferred(
    run_dir: str | Path, num_gds: int, max_offload: int, heading: str | None = None
) -> tuple[RunConfig, TeamPolicy]:
    """(config at K', the team at K' with the run's final inference weights) for deterministic use."""
    cfg, policy = transferred_policy(run_dir, num_gds, max_offload, heading)
    return cfg, build_team(cfg.train.team, policy).policy()
