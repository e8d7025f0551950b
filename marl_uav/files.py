"""Atomic file writes: write to a temporary file beside the target, then rename it into place,
so a crash or a kill never leaves half a file (the rename is atomic on one filesystem).

A temporary file is named `.marl_uav-tmp.<target name>.<random><suffix>` (`TEMP_PREFIX`): a
`kill -9` between the write and the rename leaves it behind, and `remove_temp_files(folder)` —
which `train --resume` runs under the run directory's lock — removes exactly those names, never
a file this project did not write.

JSON is written one way, `write_json` (text: `json_text`), with one rule for what JSON cannot
hold: a NaN or infinite float is written as `null` (not measured), so every file parses with any
JSON reader; numpy and torch scalars are written as the numbers they hold."""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

TEMP_PREFIX = ".marl_uav-tmp."
"""The name prefix of every temporary file `atomic_write` makes (and the only names
`remove_temp_files` removes)."""


def atomic_write(path: str | Path, write: Callable[[Path], Any]) -> Path:
    """`write(tmp)` to a fresh temporary file in `path`'s folder (same suffix, so writers that
    pick a format by the suffix — numpy's `.npz`, matplotlib — keep it), then rename onto `path`.
    The folder is created; on an error the temporary file is removed and `path` is untouched."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f"{TEMP_PREFIX}{path.name}.", suffix=path.suffix)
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


def remove_temp_files(folder: str | Path) -> list[Path]:
    """Remove the temporary files `atomic_write` left in `folder` (a killed write's); returns
    them. Only names starting with `TEMP_PREFIX` that are plain files are touched. Call it only
    while no other writer can be using the folder (under its `marl_uav.locks.dir_lock`)."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    gone = [p for p in folder.iterdir() if p.name.startswith(TEMP_PREFIX) and p.is_file() and not p.is_symlink()]
    for p in gone:
        p.unlink(missing_ok=True)
    return gone


def json_value(value: Any) -> Any:
    """`value` with the JSON rule applied: a non-finite float → None, a scalar with `.item()`
    (numpy, torch) → the Python number it holds, tuples → lists; mappings and lists recursively."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, (str, int)):
        return value
    if isinstance(value, dict):
        return {k: json_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_value(v) for v in value]
    if hasattr(value, "item"):
        return json_value(value.item())
    raise TypeError(f"cannot write a {type(value).__name__} as JSON")


def json_text(data: Any, *, compact: bool = False) -> str:
    """`data` as JSON text ending in a newline (`json_value`'s rule), indented by 2, or with no
    white space at all if `compact` (the committed reports: read by the notebook, not people)."""
    layout: dict[str, Any] = {"separators": (",", ":")} if compact else {"indent": 2}
    return json.dumps(json_value(data), allow_nan=False, **layout) + "\n"


def write_json(path: str | Path, data: Any, *, compact: bool = False) -> Path:
    """`json_text(data)` into `path`, atomically: the one JSON writer."""
    return write_text_atomic(path, json_text(data, compact=compact))
