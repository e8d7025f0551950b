"""Comparison tables and aggregation over seeds.

A `ComparisonTable` has one row per method or bound; each row holds one or more runs' metrics
(e.g. one per training seed) and shows mean ± std over them. Columns: accuracy, headroom
captured, offload success ratio (mean over the GDs that attempted), d_dev mean / max, share of
episodes within d_max, mean episode reward.

`aggregate_metrics` is the one place runs are averaged: numeric scalars and per-GD lists
(element-wise); None entries (e.g. a GD that never attempted) are skipped, and a value with no
numbers left is None. std is the sample standard deviation (ddof = 1) over runs, 0 for one run.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeGuard

from marl_uav.evaluation.bounds import headroom
from marl_uav.files import write_json

RowKind = Literal["method", "bound"]

# (column key, header, metric key, scale, unit format)
COLUMNS: tuple[tuple[str, str, str, float, str], ...] = (
    ("accuracy", "accuracy (%)", "accuracy", 100.0, "{:.2f}"),
    ("headroom", "headroom (%)", "headroom", 100.0, "{:.1f}"),
    ("offload_success", "offload success (%)", "offload_success_ratio_mean", 100.0, "{:.2f}"),
    ("d_dev_mean", "d_dev mean (m)", "d_dev_mean", 1.0, "{:.1f}"),
    ("d_dev_max", "d_dev max (m)", "d_dev_max", 1.0, "{:.1f}"),
    ("within_d_max", "within d_max (%)", "constraint_satisfied_share", 100.0, "{:.1f}"),
    ("reward", "reward", "reward_mean", 1.0, "{:.3f}"),
)


def _stats(values: Sequence[float]) -> dict[str, Any]:
    if not values:
        return {"mean": None, "std": None, "n": 0}
    n = len(values)
    mean = math.fsum(values) / n
    std = math.sqrt(math.fsum((v - mean) ** 2 for v in values) / (n - 1)) if n > 1 else 0.0
    return {"mean": mean, "std": std, "n": n}


def _is_num(v: Any) -> TypeGuard[float]:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(float(v))


def aggregate_metrics(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Mean ± std over runs, per metric: scalars -> {"mean", "std", "n"}; lists (per GD) -> a
    list of those, element-wise. Keys absent from a run or None in it are skipped for that run."""
    if not runs:
        raise ValueError("aggregate_metrics: no runs")
    keys: list[str] = []
    for r in runs:
        keys += [k for k in r if k not in keys]
    out: dict[str, Any] = {}
    for key in keys:
        vals = [r.get(key) for r in runs]
        if any(isinstance(v, list) for v in vals):
            width = max(len(v) for v in vals if isinstance(v, list))
            out[key] = [
                _stats([float(v[i]) for v in vals if isinstance(v, list) and i < len(v) and _is_num(v[i])])
                for i in range(width)
            ]
        elif all(v is None or _is_num(v) for v in vals):
            out[key] = _stats([float(v) for v in vals if _is_num(v)])
    return out


@dataclass
class _Row:
    name: str
    kind: RowKind
    runs: list[dict[str, Any]]


@dataclass
class ComparisonTable:
    """Rows = methods and bounds, each with ≥ 1 runs' metrics; cells = mean ± std over runs.

    Headroom: a run's own `headroom` metric when it has one (computed against its own bounds);
    otherwise from the table's `local_only` and `genie` rows (mean accuracies)."""

    title: str = ""
    rows: list[_Row] = field(default_factory=list)

    def add(
        self, name: str, runs: Mapping[str, Any] | Iterable[Mapping[str, Any]], *, kind: RowKind = "method"
    ) -> None:
        """Add a row (one metrics dict, or several runs of the same method)."""
        if any(r.name == name for r in self.rows):
            raise ValueError(f"ComparisonTable.add: a row named {name!r} exists already")
        runs_list = [dict(runs)] if isinstance(runs, Mapping) else [dict(r) for r in runs]
        if not runs_list:
            raise ValueError(f"ComparisonTable.add: row {name!r} has no runs")
        for r in runs_list:
            if "accuracy" not in r:
                raise ValueError(f"ComparisonTable.add: row {name!r}: a run lacks the 'accuracy' metric")
        self.rows.append(_Row(name, kind, runs_list))

    def _row(self, name: str) -> _Row | None:
        return next((r for r in self.rows if r.name == name), None)

    def _headrooms(self, row: _Row) -> list[float]:
        local, genie = self._row("local_only"), self._row("genie")
        out = []
        for run in row.runs:
            h = run.get("headroom")
            if h is None and local is not None and genie is not None:
                la = _stats([r["accuracy"] for r in local.runs])["mean"]
                ga = _stats([r["accuracy"] for r in genie.runs])["mean"]
                h = headroom(run["accuracy"], la, ga)
            if _is_num(h):
                out.append(float(h))
        return out

    def cells(self, row: _Row) -> dict[str, dict[str, Any]]:
        out = {}
        for key, _, metric, _, _ in COLUMNS:
            if key == "headroom":
                out[key] = _stats(self._headrooms(row))
            else:
                out[key] = _stats([float(r[metric]) for r in row.runs if _is_num(r.get(metric))])
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "title": self.title,
            "columns": [{"key": k, "header": h, "metric": m} for k, h, m, _, _ in COLUMNS],
            "rows": [
                {
                    "name": r.name,
                    "kind": r.kind,
                    "runs": len(r.runs),
                    "cells": self.cells(r),
                    "aggregate": aggregate_metrics(r.runs),
                }
                for r in self.rows
            ],
        }

    def _cell_texts(self, r: _Row) -> list[str]:
        cells, out = self.cells(r), [str(len(r.runs))]
        for key, _, _, scale, fmt in COLUMNS:
            c = cells[key]
            if c["mean"] is None:
                out.append("—")
            elif c["n"] > 1:
                out.append(f"{fmt.format(c['mean'] * scale)} ± {fmt.format(c['std'] * scale)}")
            else:
                out.append(fmt.format(c["mean"] * scale))
        return out

    def to_markdown(self) -> str:
        head = ["method", "runs", *(h for _, h, _, _, _ in COLUMNS)]
        lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|"]
        for r in self.rows:
            name = f"*{r.name}*" if r.kind == "bound" else r.name
            lines.append("| " + " | ".join([name, *self._cell_texts(r)]) + " |")
        title = f"**{self.title}**\n\n" if self.title else ""
        return title + "\n".join(lines) + "\n"

    def to_text(self) -> str:
        """The table for a terminal: aligned plain columns (numbers right-aligned), a bound's row
        marked `bound` in a column of its own (markdown sets it in italics)."""
        head = ["method", "row", "runs", *(h for _, h, _, _, _ in COLUMNS)]
        body = [[r.name, r.kind, *self._cell_texts(r)] for r in self.rows]
        widths = [max(len(row[i]) for row in [head, *body]) for i in range(len(head))]

        def line(cells: list[str]) -> str:
            left = [c.ljust(w) for c, w in zip(cells[:2], widths)]
            return "  ".join(left + [c.rjust(w) for c, w in zip(cells[2:], widths[2:])]).rstrip()

        rule = "  ".join("-" * w for w in widths)
        title = f"{self.title}\n\n" if self.title else ""
        return title + "\n".join([line(head), rule, *(line(b) for b in body)]) + "\n"

    def render(self, markdown: bool) -> str:
        """`to_markdown()` or `to_text()` (see `marl_uav.cliargs.wants_markdown`)."""
        return self.to_markdown() if markdown else self.to_text()

    def write_json(self, path: str | Path) -> Path:
        """Write `to_dict()` as JSON (write-then-rename: a crash never leaves half a file)."""
        return write_json(Path(path), self.to_dict())
