"""`marl-uav` command line: one subcommand per job; each lives beside the code it drives.

Subcommand modules expose `register(subparsers)`; they are imported only when the CLI starts,
so importing marl_uav stays cheap.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# (module, attribute): each `register(subparsers)` adds one or more subcommands.
_COMMANDS = (
    ("marl_uav.inference.cli", "register"),  # prepare, table, probe-ratios
    ("marl_uav.envs.cli", "register"),  # scenario, bench
    ("marl_uav.training.cli", "register"),  # train, evaluate, run
    ("marl_uav.experiments.cli", "register"),  # sweep, plot
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="marl-uav",
        description="UAV-assisted cooperative edge inference and HDRL-MoE.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module, attr in _COMMANDS:
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name == module:  # not built yet in this checkout
                continue
            raise
        getattr(mod, attr)(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from marl_uav.inference.table import TableError
    from marl_uav.schema import ConfigError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ConfigError, TableError) as exc:
        print(f"marl-uav {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
