"""Checkpoints of a training run, and loading a trained policy.

A checkpoint is everything needed to continue bit-identically (CPU): networks, target networks,
optimisers, the replay, the RNG streams (numpy exploration and replay generators, the torch
actor-noise generator), the episode counter (annealing is a function of it) and λ. It holds only
tensors and plain Python values, so `torch.load(path, weights_only=True)` reads it. Files are
written to `NAME.tmp` and renamed, so a kill never leaves half a checkpoint.

`load_policy(run_dir)` rebuilds the trained team for deterministic use (explore=False).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from agents.base import TeamPolicy
from agents.learned import learned_team
from marl_uav.schema import ConfigError, from_dict, read_yaml
from marl_uav.training.config import RunConfig

CHECKPOINT = "checkpoint.pt"
POLICY = "policy.pt"
CONFIG = "config.yaml"
FORMAT_VERSION = 1


def save_atomic(obj: Any, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    state = torch.load(path, weights_only=True)
    if state.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{path}: checkpoint format {state.get('format_version')}, expected {FORMAT_VERSION}")
    return state


def load_run_dir_config(run_dir: str | Path) -> RunConfig:
    path = Path(run_dir) / CONFIG
    if not path.is_file():
        raise ConfigError(f"{run_dir} is not a run directory: no {CONFIG}")
    return from_dict(RunConfig, read_yaml(path))


def load_policy(run_dir: str | Path) -> tuple[RunConfig, TeamPolicy]:
    """The trained team of a run directory (the final `policy.pt`, else the latest checkpoint)."""
    from marl_uav.training.trainer import build_learner

    run_dir = Path(run_dir)
    cfg = load_run_dir_config(run_dir)
    if not (run_dir / POLICY).is_file() and not (run_dir / CHECKPOINT).is_file():
        raise ConfigError(
            f"{run_dir} holds no trained policy ({POLICY} or {CHECKPOINT}); for a `marl-uav run` directory "
            "evaluate one of its method subdirectories"
        )
    learner, _ = build_learner(cfg)
    policy_path = run_dir / POLICY
    if policy_path.is_file():
        state = torch.load(policy_path, weights_only=True)
        for name in ("uav", "inference"):
            m = getattr(learner, name)
            if m is not None:
                m.load_state_dict(state[name])
    else:
        learner.load_state_dict(load_checkpoint(run_dir / CHECKPOINT)["learner"])
    for m in (learner.uav, learner.inference):
        if m is not None:
            m.eval()
    return cfg, learned_team(cfg.train.method, learner.uav, learner.inference)
