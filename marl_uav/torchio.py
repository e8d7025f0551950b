"""torch files written whole or not at all: checkpoints, policies, models.

Apart from `marl_uav.files` (the atomic write itself), which the numpy-only floors — the sim,
the logit table — stand on: importing this module loads torch.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path
from typing import Any

import torch

from marl_uav.files import atomic_write


def torch_save_atomic(obj: Any, path: str | Path) -> Path:
    """`torch.save(obj)` into `path`, atomically (`marl_uav.files.atomic_write`: a temporary file
    beside it, renamed into place; on an error `path` is untouched). A write that fails (a full
    disk, a file-size limit) is the `OSError` it is, naming `path` — torch's zip writer reports
    it as a RuntimeError about stream positions."""

    def save(tmp: Path) -> None:
        try:
            torch.save(obj, tmp)
        except RuntimeError as exc:
            raise _write_error(tmp, Path(path), exc) from None

    return atomic_write(path, save)


def _write_error(tmp: Path, path: Path, exc: RuntimeError) -> BaseException:
    """The OSError behind torch's failed write (probed: one more byte appended to `tmp`), else `exc`."""
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_APPEND)
        try:
            os.write(fd, b"\0")
        finally:
            os.close(fd)
    except OSError as probe:
        return OSError(probe.errno, probe.strerror, str(path))
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    if "writ" in text or "pos" in text:  # the zip writer's own words for a short write
        return OSError(errno.EIO, f"torch could not write the file ({text})", str(path))
    return exc
