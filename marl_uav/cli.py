"""`marl-uav` command line: one subcommand per job; each lives beside the code it drives.

Subcommand modules expose `register(subparsers)`; they are imported only when the CLI starts,
so importing marl_uav stays cheap.

Every expected failure — a config, YAML, table, dataset, checkpoint or file-system problem, or a
training run that turned non-finite — is printed as one line, `marl-uav COMMAND: error: …`,
with exit status 2 and no traceback; `--debug` (anywhere on the command line) shows the
traceback instead. Anything else is a bug and keeps its traceback.

Trust (`agents.trust`): a config file, sweep file or run directory never makes a command import
code. `--trust-parts MOD[,MOD:Class…]` (anywhere on the line, repeatable) trusts those modules
for this command, and so does an import path typed in one of its `--set train.team.<group>=…`.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# (module, attribute): each `register(subparsers)` adds one or more subcommands.
_COMMANDS = (
    ("marl_uav.inference.cli", "register"),  # prepare, table, probe-ratios
    ("marl_uav.tools.cli", "register"),  # scenario, bench
    ("marl_uav.runs.cli", "register"),  # train, evaluate, run
    ("marl_uav.experiments.cli", "register"),  # sweep, plot
    ("marl_uav.experiments.report_cli", "register"),  # report
    ("marl_uav.evaluation.cli", "register"),  # bounds
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="marl-uav",
        description="UAV-assisted cooperative edge inference and HDRL-MoE.",
    )
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error (anywhere on the line)")
    parser.add_argument(
        "--trust-parts",
        metavar="MOD[,MOD:Class]",
        help="import these user parts if a config or run directory names them (anywhere on the line, repeatable; "
        "a config file alone never imports code)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module, attr in _COMMANDS:
        getattr(importlib.import_module(module), attr)(sub)
    return parser


def expected_errors() -> tuple[type[BaseException], ...]:
    """The exceptions that mean bad input or a bad file (not a bug): one line, exit status 2."""
    from marl_uav.inference.datasets import DatasetError
    from marl_uav.logits.table import TableError
    from marl_uav.schema import ConfigError
    from marl_uav.training.rundir import CheckpointError, NonFiniteError

    return (ConfigError, TableError, DatasetError, OSError, CheckpointError, NonFiniteError)


def one_line(exc: BaseException) -> str:
    """An expected error as one line (an OSError as `what: file`)."""
    if isinstance(exc, OSError) and exc.strerror:
        names = " -> ".join(str(f) for f in (exc.filename, exc.filename2) if f is not None)
        text = f"{exc.strerror}: {names}" if names else exc.strerror
    else:
        text = str(exc) or type(exc).__name__
    return "; ".join(line.strip() for line in text.splitlines() if line.strip())


def trust_options(argv: list[str]) -> tuple[list[str], list[str]]:
    """(argv without its `--trust-parts X` / `--trust-parts=X`, the X's); a flag without a value
    stays for argparse to report."""
    rest, trusted = [], []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a.startswith("--trust-parts="):
            trusted.append(a.split("=", 1)[1])
        elif a == "--trust-parts" and i + 1 < len(argv) and not argv[i + 1].startswith("-"):
            trusted.append(argv[i + 1])
            i += 1
        else:
            rest.append(a)
        i += 1
    return rest, trusted


def main(argv: list[str] | None = None) -> int:
    from agents.trust import allowed_parts, typed_parts

    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv, trusted = trust_options([a for a in argv if a != "--debug"])
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with allowed_parts([*trusted, *typed_parts(getattr(args, "overrides", None) or [])]):
            return int(args.func(args) or 0)
    except BrokenPipeError:  # the reader closed the pipe (`marl-uav config | head`): not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # nothing more to flush there
        return 0
    except expected_errors() as exc:
        if debug:
            raise
        print(f"marl-uav {args.command}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if debug:
            raise
        print(f"marl-uav {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
