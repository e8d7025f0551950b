"""torch files written whole or not at all: checkpoints, policies, models.

Apart from `marl_uav.files` (the atomic write itself), which the numpy-only floors — the sim,
the logit table — stand on: importing this module loads torch.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from marl_uav.files import atomic_write


def torch_save_atomic(obj: Any, path: str | Path) -> Path:
    """`torch.save(obj)` into `path`, atomically (`marl_uav.files.atomic_write`: a temporary file
    beside it, renamed into place; on an error `path` is untouched)."""
    return atomic_write(path, lambda tmp: torch.save(obj, tmp))
