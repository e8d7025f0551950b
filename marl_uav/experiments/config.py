"""Experiment (sweep) files: which methods, seeds and run-config grid points to train and evaluate.

An experiment YAML under `configs/experiments/` holds values only (unknown keys are errors):

    name: paper_fig3
    description: Fig. 3 — accuracy vs d_max
    base: null                       # a run-config YAML (sections scenario/train/eval/run), or null
    methods: [hdrl_moe, hdrl, hdrl_ue, ft, gi]   # presets (marl_uav.training.config.PRESETS)
    seeds: [0, 1, 2]                 # training seeds (train.seed)
    overrides: ["scenario.gds.count=4"]       # `--set` strings applied to every run
    grid:                            # the Cartesian product of the axes; each point is a group
      - key: scenario.reward.d_max_m
        values: [400, 600, 800, 1000]
    variants:                        # optional: named points (several keys tied together, or
      - {}                           # one-at-a-time changes), crossed with the grid; {} = the base
      - {scenario.gds.count: 8, scenario.offload.max_offload: 4}

A method is a preset team; an ablation over parts is a grid axis over a team key, e.g.
`{key: train.team.router, values: [learned, greedy_entropy, random]}` (the grid applies after
the preset).

A relative `base` is resolved against the experiment file's folder.
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from marl_uav.hdrl.config import canonical_train_key
from marl_uav.schema import ConfigError, load
from marl_uav.training.config import PRESETS


def _full(key: str) -> str:
    """A dotted run-config key in its full form (`train.seed` → `train.loop.seed`)."""
    return ".".join(canonical_train_key([p.strip() for p in key.split(".")]))


@dataclass(frozen=True, kw_only=True)
class GridAxis:
    """One swept run-config field."""

    key: str
    """Dotted run-config key, e.g. `scenario.reward.d_max_m`."""
    values: tuple[Any, ...]
    """Values it takes (YAML scalars)."""

    def __post_init__(self) -> None:
        if not self.key or "." not in self.key:
            raise ConfigError(
                f"grid.key: expected a dotted run-config key like scenario.reward.d_max_m, got {self.key!r}"
            )
        if not self.values:
            raise ConfigError(f"grid.values: axis {self.key} has no values")
        if len(set(map(repr, self.values))) != len(self.values):
            raise ConfigError(f"grid.values: axis {self.key} repeats values: {list(self.values)}")


@dataclass(frozen=True, kw_only=True)
class ExperimentConfig:
    """A multi-seed experiment: methods × seeds × grid points, each trained then evaluated."""

    name: str
    """Short name (used in result file titles)."""
    description: str = ""
    """What the experiment reproduces (paper figure/table)."""
    base: str | None = None
    """Run-config YAML the runs start from (None = the paper's defaults)."""
    methods: tuple[str, ...]
    """Preset teams (`marl_uav.training.config.PRESETS`: hdrl_moe, hdrl, hdrl_ue, ft, gi,
    decentralised); each run starts from its preset's overrides."""
    seeds: tuple[int, ...] = (0, 1, 2)
    """Training seeds (`train.seed`); results are mean ± std over them."""
    overrides: tuple[str, ...] = ()
    """`section.key=value` overrides applied to every run (before the grid point's)."""
    grid: tuple[GridAxis, ...] = ()
    """Swept run-config fields (Cartesian product); empty = one group."""
    variants: tuple[Any, ...] = ()
    """Points that are not a product: each a mapping {dotted key: value} applied together (Table V's
    K with U = K/2; Table III's one-hyper-parameter-at-a-time rows; `{}` = the base), crossed with
    the grid. Empty = the grid alone."""

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name:
            raise ConfigError(f"name: expected a non-empty name without '/', got {self.name!r}")
        if not self.methods:
            raise ConfigError("methods: name at least one method")
        bad = [m for m in self.methods if m not in PRESETS]
        if bad:
            raise ConfigError(f"methods: unknown method(s) {bad}; known: {list(PRESETS)}")
        if len(set(self.methods)) != len(self.methods):
            raise ConfigError(f"methods: duplicates in {list(self.methods)}")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds) or min(self.seeds) < 0:
            raise ConfigError(f"seeds: need distinct non-negative seeds, got {list(self.seeds)}")
        keys = [_full(a.key) for a in self.grid]  # one spelling of each key (`train.x` is `train.<part>.x`)
        if len(set(keys)) != len(keys):
            raise ConfigError(f"grid: an axis key appears twice: {keys}")
        for o in self.overrides:
            if "=" not in o:
                raise ConfigError(f"overrides: {o!r} is not section.key=value")
        seen: set[str] = set()
        for i, v in enumerate(self.variants):
            if not isinstance(v, dict) or any(not isinstance(k, str) or "." not in k for k in v):
                raise ConfigError(
                    f"variants[{i}]: expected a mapping of dotted run-config keys to values, e.g. "
                    f"{{scenario.gds.count: 8}}, got {v!r}"
                )
            clash = sorted({_full(k) for k in v} & set(keys))
            if clash:
                raise ConfigError(f"variants[{i}]: {clash} also a grid axis; set a key in one place")
            label = repr(sorted(v.items(), key=lambda kv: kv[0]))
            if label in seen:
                raise ConfigError(f"variants[{i}]: repeats an earlier variant {v!r}")
            seen.add(label)
        keys = keys + [_full(k) for v in self.variants for k in v]
        reserved = "train.loop.seed"
        if reserved in keys or any(_full(o.split("=", 1)[0]) == reserved for o in self.overrides):
            raise ConfigError(f"overrides/grid: {reserved} (train.seed) is set by seeds, not by overrides")

    def grid_points(self) -> list[dict[str, Any]]:
        """Every grid point as {key: value}, in axis order, each crossed with every variant (one
        empty point without a grid or variants)."""
        combos = [
            dict(zip([a.key for a in self.grid], combo)) for combo in itertools.product(*(a.values for a in self.grid))
        ]
        return [{**c, **v} for c in combos for v in (self.variants or ({},))]


def load_experiment(path: str | Path, overrides: list[str] | None = None) -> tuple[ExperimentConfig, Path]:
    """Read an experiment YAML strictly; returns it with `base` resolved, and the file's path."""
    path = Path(path)
    exp = load(ExperimentConfig, path, overrides)
    if exp.base is not None:
        base = Path(exp.base)
        if not base.is_absolute():
            base = (path.parent / base).resolve()
        if not base.is_file():
            raise ConfigError(f"base: run config {base} does not exist")
        exp = dataclasses.replace(exp, base=str(base))
    return exp, path
