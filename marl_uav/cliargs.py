"""The options every `marl-uav` command spells alike: `--config`, `--set`, `--out`, `--no-progress`.

Each command module calls `add_common(parser, …)` with the help its own files need (a run
config, a scenario, an experiment, a prepare config); the parsed values are always
`args.config` (a Path or None), `args.overrides` (the list of `--set` strings, in order),
`args.out` (a Path or None) and `args.no_progress`. A `--set` key has one spelling in every
command, the run config's (`scenario.gds.count=8`, `train.episodes=50`); a command that also
takes the short scenario form (`gds.count=8`) says the full one through `note` (a stderr line
starting `warning:`, so an error stays the one line it is). Nothing here imports beyond the
standard library.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path


def add_common(
    p: argparse.ArgumentParser,
    *,
    config: str | None = None,
    config_required: bool = False,
    overrides: str | None = None,
    example: str = "section.key=value",
    out: str | None = None,
    out_required: bool = False,
    out_default: str | None = None,
    progress: bool = False,
) -> None:
    """Add the shared options to `p`. `config` / `overrides` / `out`: the help text of `--config`
    / `--set` / `--out` (None: the command has no such option); `example`: a `--set` value of
    this command's kind, e.g. `train.episodes=50`; `progress`: add `--no-progress`."""
    if config is not None:
        p.add_argument("--config", type=Path, required=config_required, default=None, help=config)
    if overrides is not None:
        p.add_argument(
            "--set",
            dest="overrides",
            action="append",
            default=[],
            metavar="KEY=VALUE",
            help=f"{overrides}, e.g. --set {example} (repeatable; applied in order)",
        )
    if out is not None:
        p.add_argument(
            "--out",
            type=Path,
            required=out_required,
            default=None if out_default is None else Path(out_default),
            help=out,
        )
    if progress:
        p.add_argument(
            "--no-progress",
            action="store_true",
            help="no progress bar (a bar is shown only on a terminal; piped output gets a line now and then)",
        )


def note(message: str) -> None:
    """A one-line note on stderr (a short `--set` key's full spelling), never an error."""
    print(f"warning: {message}", file=sys.stderr)


@contextmanager
def notes_after() -> Iterator[Callable[[str], None]]:
    """Collect notes in the block and print them (`note`) once it succeeded: a config that fails
    to load is answered by its one error line alone."""
    held: list[str] = []
    yield held.append
    for message in held:
        note(message)


def add_markdown(p: argparse.ArgumentParser) -> None:
    """`--markdown`: print the command's tables as markdown on a terminal too."""
    p.add_argument(
        "--markdown",
        action="store_true",
        help="print tables as markdown (the default when stdout is not a terminal: piped or redirected)",
    )


def wants_markdown(args: argparse.Namespace) -> bool:
    """Markdown when asked (`--markdown`) or when stdout is not a terminal (piped, redirected, a
    file: what a README or an issue pastes); aligned plain text on a terminal."""
    return bool(getattr(args, "markdown", False)) or not sys.stdout.isatty()
