"""Atomic file writes: write to a temporary file beside the target, then rename it into place,
so a crash or a kill never leaves half a file (the rename is atomic on one filesystem)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any


def atomic_write(path: str | Path, write: Callable[[Path], Any]) -> Path:
    """`write(tmp)` to a fresh temporary file in `path`'s folder (same suffix, so writers that
    pick a format by the suffix — numpy's `.npz`, matplotlib — keep it), then rename onto `path`.
    The folder is created; on an error the temporary file is removed and `path` is untouched."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_text_atomic(path: str | Path, text: str) -> Path:
    """`text` into `path`, atomically (`atomic_write`)."""
    return atomic_write(path, lambda tmp: tmp.write_text(text))
