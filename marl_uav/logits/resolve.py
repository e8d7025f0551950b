"""Resolving a scenario's `data.table` setting to a validated logit table."""

from __future__ import annotations

from marl_uav.logits.synthetic import synthetic_table
from marl_uav.logits.table import HOW_TO_BUILD, SHIPPED_TABLES, LogitTable, TableError, shipped_table_path


def resolve_table(spec: str, *, ratios: tuple[float, ...], samples: int = 2000, seed: int = 0) -> LogitTable:
    """`shipped` | `shipped_low_ratio` | `synthetic` | path -> a validated table whose ratios
    match `ratios`."""
    if spec == "synthetic":
        table = synthetic_table(ratios=ratios, samples_per_split=samples, seed=seed)
    elif spec in SHIPPED_TABLES:
        path = shipped_table_path(spec)
        if not path.is_file():
            raise TableError(
                f"the shipped logit table {path} is missing from this install; {HOW_TO_BUILD} "
                "and pass it as data.table=PATH, or use data.table=synthetic for tests"
            )
        table = LogitTable.load(path)
    else:
        table = LogitTable.load(spec)
    table.check_ratios(ratios)
    return table
