"""One colour per method, one style per reference line and one label per GD, for every figure
and table the project draws.

A run's training curve, its map of flown paths, a sweep's accuracy and per-GD plots and the §V
figures all colour a method by `method_colour(name)`, so HDRL-MoE is the same blue in each of
them; the reference rows (greedy on the reference path, local-only, the genies) are drawn as
grey or black lines of their own style (`REFERENCE_LINES`), never in a method's colour. A name
the table does not know (a user's team, a sweep's `structured`) gets a colour from the rest of
the cycle by a stable hash of its name: the same in every figure and every process. Pure data:
nothing here imports matplotlib.

GDs are numbered from 0 everywhere (`gd_label`): GD k is the agent `expert_k`, entry k of every
per-GD list, `gd{k}` in a flight family's name; the paper counts from 1 (its GD 1 is GD 0).
"""

from __future__ import annotations

import zlib
from typing import Any

METHOD_COLOURS: dict[str, str] = {
    "hdrl_moe": "tab:blue",
    "ft": "tab:orange",
    "gi": "tab:green",
    "hdrl": "tab:purple",
    "hdrl_ue": "tab:pink",
    "decentralised": "tab:brown",
    "greedy_reference_path": "black",
    "serve_greedy": "tab:olive",
    "random": "tab:gray",
}
"""The paper's methods and the run table's heuristics. tab:red is left out: the maps ring the
offloading GDs in it."""

OTHER_COLOURS = ("tab:cyan", "darkgoldenrod", "slateblue", "teal", "crimson", "darkkhaki", "indigo", "sienna")
"""The colours of the methods `METHOD_COLOURS` does not name (by a hash of the name)."""

REFERENCE_LINES: dict[str, dict[str, Any]] = {
    "greedy_reference_path": {"label": "greedy on the reference path", "color": "black", "ls": "-."},
    "local_only": {"label": "local-only", "color": "0.45", "ls": ":"},
    "genie": {"label": "genie", "color": "0.45", "ls": "--"},
}
"""How a reference row is drawn as a horizontal line (matplotlib `plot` keywords)."""


def method_colour(name: str) -> str:
    """The colour of method (or team) `name` in every figure."""
    if name in METHOD_COLOURS:
        return METHOD_COLOURS[name]
    return OTHER_COLOURS[zlib.crc32(name.encode()) % len(OTHER_COLOURS)]


def method_zorder(name: str) -> float:
    """Drawing order of a method's line: HDRL-MoE, the paper's method, above the others (a line
    it shares with GI's or FT's stays visible)."""
    return 2.5 if name == "hdrl_moe" else 2.0


def gd_label(k: int) -> str:
    """GD k's label on every map, table, bar plot and printed report: GD 0 … GD K−1."""
    return f"GD {k}"
