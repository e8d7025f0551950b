"""The options every `marl-uav` command spells alike: `--config`, `--set`, `--out`, `--no-progress`.

Each command module calls `add_common(parser, …)` with the help its own files need (a run
config, a scenario, an experiment, a prepare config); the parsed values are always
`args.config` (a Path or None), `args.overrides` (the list of `--set` strings, in order),
`args.out` (a Path or None) and `args.no_progress`. Nothing here imports beyond argparse.
"""

from __future__ import annotations

import argparse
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
