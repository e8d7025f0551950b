"""Progress on the command line: a tqdm bar on a terminal, never carriage returns in a log file.

tqdm redraws its bar with `\\r`; written to a pipe or a file, every redraw stays in it. So the
commands show bars only when stderr is a terminal (`bars_wanted`): `train`, `run`, `sweep` and
`prepare` pass `progress=bars_wanted(...)` to the code they drive. A command of a few slow steps
(`evaluate`) uses `Steps`: the bar on a terminal, and piped, one plain line per step, at most
one every `min_interval_s` seconds (and the last one always), so a log shows it is alive.
"""

from __future__ import annotations

import sys
import time
from typing import IO, Any

from tqdm import tqdm


def is_terminal(stream: IO[str] | None = None) -> bool:
    """Whether `stream` (default: stderr, where progress goes) is a terminal."""
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    return bool(isatty and isatty())


def bars_wanted(progress: bool) -> bool:
    """`progress` (the command's `--no-progress` not given) and stderr a terminal."""
    return progress and is_terminal()


class Steps:
    """Progress over `total` named steps: `done(name)` after each, `close()` at the end."""

    def __init__(
        self,
        total: int,
        desc: str,
        *,
        enabled: bool = True,
        stream: IO[str] | None = None,
        min_interval_s: float = 10.0,
    ) -> None:
        self.total, self.desc, self.count = total, desc, 0
        self.stream = sys.stderr if stream is None else stream
        self.min_interval_s = min_interval_s
        self.t0 = self._last = time.perf_counter()
        self.bar: tqdm[Any] | None = None
        self.lines = enabled and not is_terminal(self.stream)
        if enabled and not self.lines:
            self.bar = tqdm(total=total, desc=desc, unit="step", file=self.stream, dynamic_ncols=True, leave=False)

    def done(self, name: str) -> None:
        self.count += 1
        if self.bar is not None:
            self.bar.set_postfix_str(name)
            self.bar.update()
            return
        now = time.perf_counter()
        if self.lines and (now - self._last >= self.min_interval_s or self.count == self.total):
            self._last = now
            print(
                f"{self.desc}: {self.count}/{self.total} steps ({name} done, {now - self.t0:.1f} s)",
                file=self.stream,
                flush=True,
            )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
