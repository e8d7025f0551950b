"""Checkpoints of a training run, and loading a trained policy.

A checkpoint is everything needed to continue bit-identically (CPU): networks, target networks,
optimisers, the replay, the RNG streams (numpy exploration and replay generators, the torch
actor-noise generator), the episode counter (annealing is a function of it) and λ. It holds only
tensors and plain Python values, so `torch.load(path, weights_only=True)` reads it. Files are
written atomically (`rundir.save_checkpoint`), so a kill never leaves half a checkpoint; the
previous checkpoint is kept beside the latest (`checkpoint.prev.pt`), and a latest that cannot be
read (truncated, damaged) falls back to it.

Every file read here that is missing, truncated, damaged, not ours or refused by the weights-only
unpickler raises `CheckpointError` naming the file (never torch's advice to load it unsafely).

`marl_uav.runs.evaluate.load_policy(run_dir)` rebuilds the trained team from a run directory.
"""

from __future__ import annotations

import pickle
import sys
import warnings
from pathlib import Path
from typing import Any

import torch

from marl_uav.training.rundir import CHECKPOINT, PREVIOUS, CheckpointError

FORMAT_VERSION = 1


CHECKPOINT_KEYS = ("format_version", "episode", "lambda", "config", "learner", "replay", "rng")


def first_line(exc: BaseException) -> str:
    """The first sentence of an exception's message (torch's run on for lines)."""
    lines = str(exc).strip().splitlines()
    return (lines[0].split(". ")[0] if lines else type(exc).__name__)[:160]


def read_torch_file(path: Path, what: str) -> dict[str, Any]:
    """`torch.load(path, weights_only=True)` as a dict, or CheckpointError naming the file."""
    if not path.is_file():
        raise CheckpointError(f"{what} {path} {'is not a file' if path.exists() else 'does not exist'}")
    try:
        with warnings.catch_warnings():  # torch warns about legacy (raw-pickle) files: the error below says it
            warnings.simplefilter("ignore")
            state = torch.load(path, weights_only=True)
    except pickle.UnpicklingError:
        # torch's message suggests weights_only=False; a marl_uav file never needs it, so refuse.
        raise CheckpointError(
            f"{what} {path}: refused: it holds objects other than tensors and plain values, which marl_uav "
            "never writes (it is loaded with weights_only=True); it is not a marl_uav file"
        ) from None
    except Exception as exc:  # noqa: BLE001 - zip, EOF, OS errors: all one clear message
        raise CheckpointError(f"{what} {path}: cannot be read (truncated or damaged?): {first_line(exc)}") from None
    if not isinstance(state, dict):
        raise CheckpointError(f"{what} {path}: expected a dict of tensors, got {type(state).__name__}")
    return state


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    state = read_torch_file(path, "checkpoint")
    if state.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"checkpoint {path}: format {state.get('format_version')!r}, expected {FORMAT_VERSION}")
    missing = [k for k in CHECKPOINT_KEYS if k not in state]
    if missing:
        raise CheckpointError(f"checkpoint {path}: lacks {', '.join(missing)}; it is not a marl_uav checkpoint")
    return state


def load_latest_checkpoint(run_dir: Path) -> tuple[dict[str, Any], Path]:
    """The latest checkpoint of `run_dir`, or the previous one (with a warning on stderr) when the
    latest is missing or cannot be read; CheckpointError if neither can."""
    latest, prev = run_dir / CHECKPOINT, run_dir / PREVIOUS
    try:
        return load_checkpoint(latest), latest
    except CheckpointError as exc:
        if not prev.is_file():
            raise
        try:
            state = load_checkpoint(prev)
        except CheckpointError:
            raise exc from None
        print(f"warning: {exc}; using the previous checkpoint {prev} (episode {state['episode']})", file=sys.stderr)
        return state, prev
