"""The README's examples run, and CI runs the README's test command."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_readme_python_examples_run() -> None:
    blocks = re.findall(r"```python\n(.*?)```", README, flags=re.S)
    assert blocks, "the README should show how to use the env"
    for code in blocks:
        exec(compile(code, "README.md", "exec"), {})  # noqa: S102 - our own README


def test_ci_runs_the_readme_test_command() -> None:
    quick = README[README.index("## Quick start") :]
    block = re.search(r"```bash\n(.*?)```", quick, flags=re.S)
    assert block, "the quick start shows its commands in a bash block"
    commands = [line for line in block.group(1).splitlines() if line.strip() and not line.startswith("#")]
    assert len(commands) == 2, "the quick start is two commands: the main job, the tests"
    main_job, tests = commands
    assert main_job.startswith("python3 -m venv .venv && ") and main_job.endswith("marl-uav run")
    assert tests == ".venv/bin/pytest", "the tests reuse the main job's environment"
    ci = (ROOT / ".ci" / "run").read_text()
    assert '.venv/bin/pip install -q -e ".[dev]"' in ci and "\n.venv/bin/pytest\n" in ci


MAX_LINES, MAX_WIDTH = 120, 100
"""The README's size: lines, and characters a line (tables and links included)."""


def test_readme_is_a_front_page() -> None:
    """What it is, the two commands, the env snippet, a headline table, the commands, the docs
    map: at most 120 lines of at most 100 characters (so results are a table, not one long line);
    the results live in docs/results/ and the README links them."""
    lines = README.splitlines()
    assert len(lines) <= MAX_LINES, len(lines)
    wide = [(i, len(line)) for i, line in enumerate(lines, 1) if len(line) > MAX_WIDTH]
    assert not wide, f"README lines over {MAX_WIDTH} characters (line, length): {wide}"
    assert "docs/results/summary.md" in README and (ROOT / "docs" / "results" / "summary.md").is_file()
    for link in re.findall(r"\]\((docs/[^)#]+)", README):
        assert (ROOT / link).exists(), link


def test_readme_command_table_lists_real_subcommands() -> None:
    import argparse

    from marl_uav.cli import build_parser

    listed = set(re.findall(r"^\| `marl-uav ([a-z-]+)", README, flags=re.M))
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert listed, "the README should list the commands"
    assert listed <= set(sub.choices), listed - set(sub.choices)
    assert "probe-ratios" in listed


def test_the_docs_type_no_test_counts() -> None:
    """A test count typed into prose goes stale with the next test; the README's CI line (the
    last fresh-clone run, dated) is the one place that records one."""
    import re

    count = re.compile(r"\b\d[\d,]* (passed|failed|skipped|xfailed|tests)\b")
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    typed = [
        f"{p.relative_to(ROOT)}:{i}"
        for p in pages
        for i, line in enumerate(p.read_text().splitlines(), 1)
        if count.search(line) and not (p.name == "README.md" and line.startswith("CI: "))
    ]
    assert not typed, typed
