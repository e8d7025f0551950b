"""The logit table: cached inference outcomes of the split model, so episodes never run a CNN.

For every sample of the DRL-train, validation and test splits it holds the label, the local
classifier's probabilities p^d and the UAV-side probabilities p^s at every ratio ω ∈ Ω∖{0},
plus provenance (dataset, split seed, model hash, table version, feature dimension,
accuracies). On disk: one `.npz` (probabilities as float16 to keep it small) with the
provenance as a JSON string; written then renamed.

This module is numpy-only; building a table from a model lives in `marl_uav.inference.build`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from marl_uav.files import atomic_write

TABLE_VERSION = 1
SPLITS = ("drl_train", "val", "test")
SHIPPED_TABLE = "fashion_mnist_table.npz"
SHIPPED_TABLES = {
    "shipped": SHIPPED_TABLE,
    "shipped_low_ratio": "fashion_mnist_low_ratio_table.npz",
}
"""The tables inside the package, by the name `data.table` takes: the default build (paper Ω)
and the low-ratio build (Ω = {0, 0.01, 0.02, 0.0275}, 5,000-sample validation and test splits;
`configs/prepare/fashion_mnist_low_ratio.yaml`)."""
_SUM_TOL = 2e-2  # float16 storage: a probability row sums to 1 within ~1e-3 per entry


class TableError(ValueError):
    """A logit table is missing, malformed or does not match what the scenario expects."""


HOW_TO_BUILD = "build one with `marl-uav prepare --dataset fashion-mnist --out PATH`"


@dataclass(frozen=True)
class LogitSplit:
    """One split's outcomes. S samples, C classes, R = |Ω∖{0}| ratios."""

    labels_S: np.ndarray
    """(S,) int64 true classes."""
    p_local_SC: np.ndarray
    """(S, C) local classifier probabilities p^d."""
    p_uav_SRC: np.ndarray
    """(S, R, C) UAV-side probabilities p^s at each nonzero ratio."""

    @property
    def size(self) -> int:
        return int(self.labels_S.shape[0])

    def local_entropy(self) -> np.ndarray:
        """(S,) t = -Σ_c p^d_c log p^d_c (nats)."""
        p = self.p_local_SC.astype(np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            return -np.sum(np.where(p > 0, p * np.log(p), 0.0), axis=1)

    def local_accuracy(self) -> float:
        return float(np.mean(self.p_local_SC.argmax(1) == self.labels_S))

    def uav_accuracy(self) -> list[float]:
        return [float(v) for v in np.mean(self.p_uav_SRC.argmax(2) == self.labels_S[:, None], axis=0)]


@dataclass(frozen=True)
class LogitTable:
    """Labels and probabilities per split, the ratios they were computed at, and provenance."""

    ratios: tuple[float, ...]
    """Ω∖{0}, increasing: the ratios of the `p_uav_SRC` axis R."""
    splits: dict[str, LogitSplit]
    provenance: dict[str, Any] = field(default_factory=dict)
    source: str = "<memory>"
    """Where it was loaded from (for error messages)."""

    @property
    def num_classes(self) -> int:
        return int(next(iter(self.splits.values())).p_local_SC.shape[1])

    def split(self, name: str) -> LogitSplit:
        if name not in self.splits:
            raise TableError(f"logit table {self.source} has no split {name!r}; it has {sorted(self.splits)}")
        return self.splits[name]

    def accuracy_summary(self) -> dict[str, Any]:
        """Per split: local accuracy and UAV accuracy at each ratio."""
        return {
            name: {
                "samples": s.size,
                "local_accuracy": s.local_accuracy(),
                "uav_accuracy": dict(zip([str(r) for r in self.ratios], s.uav_accuracy())),
            }
            for name, s in self.splits.items()
        }

    def validate(self) -> None:
        """Raise TableError naming the problem if shapes, probabilities or ratios are wrong."""
        where = f"logit table {self.source}"
        r = self.ratios
        if not r or any(not (0 < x <= 1) for x in r) or any(b <= a for a, b in zip(r, r[1:])):
            raise TableError(f"{where}: ratios must be increasing values in (0, 1], got {r}")
        if not self.splits:
            raise TableError(f"{where}: holds no split")
        c = None
        for name, s in self.splits.items():
            lab, pl, pu = s.labels_S, s.p_local_SC, s.p_uav_SRC
            if lab.ndim != 1 or pl.ndim != 2 or pu.ndim != 3:
                raise TableError(
                    f"{where}: split {name}: expected labels (S,), p_local (S, C), p_uav (S, R, C); "
                    f"got {lab.shape}, {pl.shape}, {pu.shape}"
                )
            S = lab.shape[0]
            if S == 0:
                raise TableError(f"{where}: split {name} holds no samples")
            if lab.dtype.kind not in "iu":
                raise TableError(f"{where}: split {name}: labels must be integers, got dtype {lab.dtype}")
            if pl.shape[0] != S or pu.shape[0] != S:
                raise TableError(f"{where}: split {name}: sample counts differ: {lab.shape}, {pl.shape}, {pu.shape}")
            if pu.shape[1] != len(r):
                raise TableError(
                    f"{where}: split {name}: p_uav has {pu.shape[1]} ratios, the table lists {len(r)} ({r})"
                )
            if pu.shape[2] != pl.shape[1]:
                raise TableError(f"{where}: split {name}: p_uav has {pu.shape[2]} classes, p_local {pl.shape[1]}")
            c = pl.shape[1] if c is None else c
            if pl.shape[1] != c:
                raise TableError(f"{where}: split {name}: {pl.shape[1]} classes, other splits {c}")
            if S and (lab.min() < 0 or lab.max() >= c):
                raise TableError(f"{where}: split {name}: labels must lie in [0, {c}), got [{lab.min()}, {lab.max()}]")
            for arr, what in ((pl, "p_local"), (pu, "p_uav")):
                if not np.all(np.isfinite(arr)) or np.any(arr < 0):
                    raise TableError(f"{where}: split {name}: {what} holds negative or non-finite values")
                sums = arr.astype(np.float64).sum(axis=-1)
                bad = np.abs(sums - 1.0) > _SUM_TOL
                if np.any(bad):
                    worst = float(sums.flat[np.argmax(np.abs(sums - 1.0))])
                    raise TableError(
                        f"{where}: split {name}: {what} rows must sum to 1 (±{_SUM_TOL}); "
                        f"{int(bad.sum())} do not (worst {worst:.4f})"
                    )
        version = self.provenance.get("table_version", TABLE_VERSION)
        if version != TABLE_VERSION:
            raise TableError(
                f"{where}: table version {version}, this marl_uav reads version {TABLE_VERSION}; "
                f"rebuild it: {HOW_TO_BUILD}"
            )

    def check_ratios(self, scenario_nonzero_ratios: tuple[float, ...]) -> None:
        """The scenario's Ω∖{0} must be the table's ratios."""
        if not np.allclose(np.asarray(self.ratios), np.asarray(scenario_nonzero_ratios)) or len(self.ratios) != len(
            scenario_nonzero_ratios
        ):
            raise TableError(
                f"logit table {self.source} was built for ratios {self.ratios}, the scenario asks "
                f"for {scenario_nonzero_ratios} (offload.ratios without 0); rebuild it with those "
                f"ratios ({HOW_TO_BUILD}) or change offload.ratios"
            )

    def save(self, path: str | Path) -> Path:
        """Write as .npz (float16 probabilities), then rename into place."""
        self.validate()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        prov = dict(self.provenance)
        prov.setdefault("table_version", TABLE_VERSION)
        arrays: dict[str, np.ndarray] = {
            "ratios": np.asarray(self.ratios, dtype=np.float64),
            "provenance": np.asarray(json.dumps(prov, sort_keys=True)),
        }
        for name, s in self.splits.items():
            arrays[f"{name}/labels"] = s.labels_S.astype(np.int16 if self.num_classes < 32000 else np.int64)
            arrays[f"{name}/p_local"] = s.p_local_SC.astype(np.float16)
            arrays[f"{name}/p_uav"] = s.p_uav_SRC.astype(np.float16)
        return atomic_write(path, lambda tmp: np.savez_compressed(tmp, **arrays))  # type: ignore[arg-type]

    @classmethod
    def load(cls, path: str | Path) -> LogitTable:
        path = Path(path)
        if not path.is_file():
            what = "is not a file" if path.exists() else "does not exist"
            raise TableError(f"logit table {path} {what}; {HOW_TO_BUILD}")
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except Exception as exc:  # noqa: BLE001 - any unreadable file gets the same clear message
            raise TableError(f"logit table {path} is not a readable .npz ({exc}); {HOW_TO_BUILD}") from exc
        for key in ("ratios", "provenance"):
            if key not in data:
                raise TableError(f"logit table {path}: missing entry {key!r}; {HOW_TO_BUILD}")
        ratios = data["ratios"]
        if ratios.ndim != 1 or ratios.dtype.kind not in "fiu":
            raise TableError(
                f"logit table {path}: ratios must be a 1-D array of numbers, got shape {ratios.shape}, "
                f"dtype {ratios.dtype}; {HOW_TO_BUILD}"
            )
        try:
            provenance = json.loads(str(data["provenance"]))
        except ValueError as exc:
            raise TableError(f"logit table {path}: provenance is not JSON ({exc}); {HOW_TO_BUILD}") from None
        if not isinstance(provenance, dict):
            raise TableError(f"logit table {path}: provenance must be a JSON object, got {type(provenance).__name__}")
        names = sorted({k.split("/")[0] for k in data if "/" in k})
        splits = {}
        for name in names:
            try:
                splits[name] = LogitSplit(
                    labels_S=data[f"{name}/labels"].astype(np.int64),
                    p_local_SC=data[f"{name}/p_local"].astype(np.float32),
                    p_uav_SRC=data[f"{name}/p_uav"].astype(np.float32),
                )
            except KeyError as exc:
                raise TableError(f"logit table {path}: split {name} lacks {exc}") from exc
        table = cls(
            ratios=tuple(float(r) for r in ratios),
            splits=splits,
            provenance=provenance,
            source=str(path),
        )
        table.validate()
        return table


def shipped_table_path(name: str = "shipped") -> Path:
    """A table that ships inside the package (`SHIPPED_TABLES`; default: the default one)."""
    if name not in SHIPPED_TABLES:
        raise TableError(f"no shipped table {name!r}; the shipped tables are {sorted(SHIPPED_TABLES)}")
    return Path(str(resources.files("marl_uav") / "data" / SHIPPED_TABLES[name]))
