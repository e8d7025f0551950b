"""One writer per output directory: an advisory `fcntl.flock` on a lock file beside it.

Every command that writes a run or sweep directory (train, train-population, run, sweep,
evaluate) holds `dir_lock(out)` from before its first piece of work to its end. A second writer
of the same directory gets `DirectoryLocked` (a `ConfigError`: one line, exit status 2) at once,
before it does anything. The lock file is `.<name>.lock` in the directory's parent (the
directory itself does not exist yet while a fresh run is staged), holds the writer's pid for the
message, is keyed by the directory's resolved path (an alias symlink takes the same lock), and
is removed when the lock is released. The OS releases the lock when its process
dies, so a killed command never leaves a stale lock: its leftover file is locked and removed
again by the next writer.

Within one process the lock is re-entrant (`run` holds its directory while `train` takes each
method's), so nesting is safe; this module knows nothing about what the directory holds.
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from marl_uav.outputs import check_creatable
from marl_uav.schema import ConfigError

LOCK_SUFFIX = ".lock"

_HELD: dict[str, tuple[int, int]] = {}
"""Lock file path → (fd, depth) of the locks this process holds."""


class DirectoryLocked(ConfigError):
    """Another process is writing the directory (the message names it and its pid)."""


def lock_path(out: str | Path) -> Path:
    """The lock file of output directory `out`: `.<name>.lock` beside the directory it really is
    (symlinks and `..` resolved, as far as they exist), so every spelling of one directory — an
    alias symlink, a bind path, `a/../run` — takes the same lock."""
    out = Path(os.path.realpath(out))
    return out.with_name(f".{out.name}{LOCK_SUFFIX}")


def _holder(path: Path) -> str:
    try:
        pid = path.read_text().strip()
    except OSError:
        return ""
    return f" (pid {pid})" if pid.isdigit() else ""


def _acquire(path: Path, what: str, out: Path) -> int:
    """An fd holding the exclusive lock on `path` (created), or DirectoryLocked."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise DirectoryLocked(
                f"{what} {out} is in use by another marl-uav command{_holder(path)}: one writer per "
                f"directory (lock {path}); wait for it to finish or choose another {what}"
            ) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:  # not a file the previous holder unlinked after we opened it
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            return fd
        os.close(fd)


@contextmanager
def dir_lock(out: str | Path, what: str = "--out") -> Iterator[Path]:
    """Hold the write lock of directory `out` inside the block (see the module docstring).
    Parent directories the lock file needs are created, and removed again on release if they
    are still empty (a failed command leaves nothing behind)."""
    out = Path(out)
    check_creatable(out, what=what)  # a file, or under a file: the usual one-line error first
    path = lock_path(out)
    key = str(path)
    if key in _HELD:
        fd, depth = _HELD[key]
        _HELD[key] = (fd, depth + 1)
        try:
            yield path
        finally:
            fd, depth = _HELD[key]
            _HELD[key] = (fd, depth - 1)
        return
    missing = [p for p in path.parents if not p.exists()]
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = _acquire(path, what, out)
    _HELD[key] = (fd, 1)
    try:
        yield path
    finally:
        del _HELD[key]
        path.unlink(missing_ok=True)  # while still locked: a waiting writer sees the inode change
        os.close(fd)
        for p in missing:  # innermost first
            try:
                p.rmdir()
            except OSError:
                break
