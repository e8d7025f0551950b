"""Output paths of a command: checked before anything is written, removed again on failure.

The rule every command follows (train, run, sweep, prepare, evaluate): a command that fails
leaves nothing behind, except a resumable run — a directory holding a checkpoint (or a sweep's
finished `result.json`), which the same command continues (`--resume`, or rerunning it).
This module knows nothing about what a run holds; callers name the files that make one.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from marl_uav.schema import ConfigError


def check_creatable(path: Path, *, what: str = "--out", directory: bool = True) -> None:
    """`path` (a directory, or a file if `directory=False`) can be created or reused: it is not
    the wrong kind of thing, and no parent of it is a file."""
    path = Path(path)
    if path.exists():
        if directory and not path.is_dir():
            raise ConfigError(f"{what} {path} is a file; expected a directory (created if missing)")
        if not directory and path.is_dir():
            raise ConfigError(f"{what} {path} is a directory; expected a file path")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"{what} {path} lies under {parent}, which is a file")
            break


@contextmanager
def removed_on_failure(path: Path, *, keep: Iterable[str] = ()) -> Iterator[Path]:
    """On an exception in the block, remove what the block created of `path` and its parents (the
    topmost directory that did not exist before it) unless a file named in `keep` (e.g.
    `checkpoint.pt`) lies anywhere under it; then re-raise."""
    path = Path(path)
    missing = [p for p in (path, *path.parents) if not p.exists()]
    keep = set(keep)
    try:
        yield path
    except BaseException:
        top = missing[-1] if missing else None
        if top is not None and top.is_dir() and not any(p.name in keep for p in top.rglob("*")):
            shutil.rmtree(top, ignore_errors=True)
        raise
