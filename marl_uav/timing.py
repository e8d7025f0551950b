"""The measuring kit of `marl-uav bench`: options, a result row, and the interleaved median timer.

Both bench modules stand on this floor — `marl_uav.tools.bench` (the env and simulator
sections, the section table and the generated performance page) and `marl_uav.tools.bench`
(the trainer's sections) — so neither imports the other's floor upwards. It imports nothing of
the project.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field

DEFAULT_OVERRIDES = ("data.table=synthetic",)
"""The bench never needs the real logit table: the data do not change the cost per slot."""


@dataclass(frozen=True)
class BenchOptions:
    repeats: int = 5
    """Timed runs per figure; the median is reported."""
    budget_s: float = 1.0
    """Seconds per timed run."""
    quick: bool = False
    """Tiny fixed budget (smoke tests): figures are indicative only."""
    overrides: tuple[str, ...] = DEFAULT_OVERRIDES
    """`--set` overrides applied to the scenario of every measurement."""
    seed: int = 0


@dataclass(frozen=True)
class Row:
    section: str
    name: str
    value: float
    unit: str
    runs: tuple[float, ...] = field(default=())
    """Every timed run's value (the row's value is their median)."""


Section = Callable[[BenchOptions], list[Row]]
"""A bench section: the rows it measured under the options."""

Work = Callable[[float], tuple[int, float]]
"""`work(budget_s)` runs for about budget_s seconds and returns (count, seconds)."""


def measure(works: dict[str, Work], options: BenchOptions) -> dict[str, tuple[float, tuple[float, ...]]]:
    """Median count/second of each work over `repeats` runs. The runs are interleaved (one run of
    every work per round), so a background job slowing the machine hits all figures alike and
    the ratios stay fair."""
    budget = 0.05 if options.quick else options.budget_s
    repeats = 1 if options.quick else options.repeats
    for w in works.values():
        w(min(budget, 0.2))  # warm-up: caches, lazy imports, allocator
    runs: dict[str, list[float]] = {name: [] for name in works}
    for _ in range(repeats):
        for name, w in works.items():
            count, secs = w(budget)
            runs[name].append(count / secs)
    return {name: (statistics.median(v), tuple(v)) for name, v in runs.items()}


def whole_episodes(budget: float, episode: Callable[[], int]) -> tuple[int, float]:
    """Run whole episodes until `budget` seconds have passed: (units counted, seconds)."""
    count = 0
    t0 = time.perf_counter()
    while True:
        count += episode()
        elapsed = time.perf_counter() - t0
        if elapsed >= budget:
            return count, elapsed


def format_rows(rows: list[Row]) -> str:
    """The rows as the fixed-width text `marl-uav bench` prints."""
    w = max([len(r.name) for r in rows] + [10])
    lines = [f"{'section':<8} {'measure':<{w}} {'median':>14}  unit   (runs)"]
    for r in rows:
        runs = ", ".join(f"{x:.4g}" for x in r.runs)
        lines.append(f"{r.section:<8} {r.name:<{w}} {r.value:>14.4g}  {r.unit}   ({runs})")
    return "\n".join(lines)
