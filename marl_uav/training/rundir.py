"""The life of a run directory: staged until its first checkpoint, a log cut back on resume, and
the guard that stops a run whose numbers turned non-finite.

* `RunStaging(out)`: a fresh run is built in `.<name>.partial/` beside `out` and renamed to
  `out` when its first checkpoint is written, so `out` exists only as a resumable run; if the
  command fails before that, the staging directory is removed (a `kill -9` leaves it, and the
  next `train` into the same `--out` removes it). A run that already holds a checkpoint is
  continued in place, after removing the temporary files a killed checkpoint write left
  (`marl_uav.files.remove_temp_files`: only this project's own). The caller holds the
  directory's lock (`marl_uav.locks.dir_lock`), so no other writer's files are touched.
* `restore_log(path, upto, fields, record, expected)`: on resume, `log.csv` becomes the copy the
  checkpoint carries (a torn or short log loses no row); a checkpoint without one cuts the log
  back to the complete rows before its episode (`cut_log`) and refuses a log with rows missing.
* `check_finite_update` / `check_finite_parameters`: a non-finite loss, λ or network parameter
  raises `NonFiniteError` naming what and where, before it reaches a checkpoint or the sim.

* The names of a run directory's files (`CONFIG`, `LOG`, `METRICS`, `CHECKPOINT`, `PREVIOUS`,
  `POLICY`, `TRAINING_CURVE`, `TENSORBOARD`; a `marl-uav run` directory's `COMPARISON`,
  `TRAJECTORIES`): spelled
  here only; `read_metrics(run_dir)` is the one reader of `metrics.json`, `read_log` of `log.csv`.

This module holds no training logic; `trainer.train` calls these hooks.
"""

from __future__ import annotations

import csv
import math
import os
import shutil
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import torch

from marl_uav.files import atomic_write, remove_temp_files
from marl_uav.outputs import check_creatable
from marl_uav.schema import ConfigError, read_json
from marl_uav.torchio import torch_save_atomic

CONFIG = "config.yaml"
"""The resolved `RunConfig` (values only; `load_run_config` reads it back)."""
LOG = "log.csv"
"""One row per training episode (`trainer.LogRow`; `read_log` reads it)."""
METRICS = "metrics.json"
"""The training summary, and the evaluation once `marl-uav evaluate` ran (`read_metrics`)."""
CHECKPOINT = "checkpoint.pt"
"""The latest checkpoint (`marl_uav.training.checkpoint`)."""
PREVIOUS = "checkpoint.prev.pt"
"""The checkpoint before the latest (the fallback when the latest cannot be read)."""
POLICY = "policy.pt"
"""The final actors (what `load_policy` loads)."""
TRAINING_CURVE = "training_curve.png"
"""The training curve (a `marl-uav run` directory's: its methods overlaid)."""
TENSORBOARD = "tensorboard"
"""TensorBoard's event files (`train.tensorboard`)."""
COMPARISON = "comparison.md"
"""A `marl-uav run` directory's table."""
TRAJECTORIES = "trajectories.png"
"""A `marl-uav run` directory's flown paths."""
PARTIAL = ".partial"


class CheckpointError(ValueError):
    """A checkpoint or policy file is missing, damaged or not one marl_uav wrote; the message
    names the file (`marl_uav.training.checkpoint` reads them)."""


class NonFiniteError(RuntimeError):
    """Training produced a NaN or infinite loss, λ or parameter; the message names it, the
    episode, and the last good checkpoint."""


def staging_path(out: Path) -> Path:
    return out.with_name(f".{out.name}{PARTIAL}")


def holds_run(out: Path) -> bool:
    """`out` holds a training run (a latest or previous checkpoint)."""
    return (out / CHECKPOINT).exists() or (out / PREVIOUS).exists()


def check_out_dir(out: Path) -> None:
    """`--out` must be a directory we may create or a training run to continue: not a file, not
    under a file, not a non-empty directory that holds no run (mixing files with a new run)."""
    check_creatable(out)
    if out.is_dir() and not holds_run(out) and any(out.iterdir()):
        raise ConfigError(
            f"--out {out} exists and is not a training run (no {CHECKPOINT}); choose a new or empty --out"
        )


def save_checkpoint(state: dict[str, Any], run_dir: Path) -> None:
    """Write the latest checkpoint, keeping the one before it as `PREVIOUS` (a kill between the two
    steps leaves only the previous one, which `checkpoint.load_latest_checkpoint` uses)."""
    latest = run_dir / CHECKPOINT
    if latest.is_file():
        os.replace(latest, run_dir / PREVIOUS)
    torch_save_atomic(state, latest)


class RunStaging:
    """Where a run's files go until its first checkpoint (see the module docstring)."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.committed = holds_run(out)
        stale = staging_path(out)
        if stale.exists():  # left by a killed attempt at this same --out
            shutil.rmtree(stale)
        self.path = out if self.committed else stale
        if self.committed:
            remove_temp_files(out)
        missing = [p for p in (self.path, *self.path.parents) if not p.exists()]
        self._created = missing[-1] if missing else None  # the topmost directory this run creates
        self.path.mkdir(parents=True, exist_ok=True)

    def save_checkpoint(self, state: dict[str, Any]) -> None:
        """Write the checkpoint (keeping the previous one) and, the first time, put the run in place."""
        save_checkpoint(state, self.path)
        if not self.committed:
            if self.out.is_dir():
                self.out.rmdir()  # empty (checked before the run began); rename needs it gone
            os.replace(self.path, self.out)
            self.path, self.committed = self.out, True

    def __enter__(self) -> RunStaging:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if kind is not None and not self.committed and self._created is not None:
            shutil.rmtree(self._created, ignore_errors=True)


def read_log(path: Path, upto: int | None = None) -> list[dict[str, str]]:
    """The complete rows of `log.csv` (with episode < upto, if given): the one reader of the log.
    Rows a kill tore (too few or too many fields, a value that is not a number) are dropped —
    only the last row of a killed run can be torn, and `cut_log` removes it on resume."""
    path = Path(path)
    if not path.is_file():
        return []
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return []
    header, out = rows[0], []
    for row in rows[1:]:
        if len(row) != len(header):
            continue
        try:
            values = [float(v) for v in row]
        except ValueError:
            continue
        if upto is None or values[0] < upto:
            out.append(dict(zip(header, row)))
    return out


@dataclass(frozen=True)
class RunMetrics:
    """A run directory's `metrics.json`, as `read_metrics` found it: `data` is the whole file ({}
    when there is none); the properties read the training summary the trainer writes at the end of
    every session (NaN for a value written as null: the JSON rule, `marl_uav.files.write_json`)."""

    data: dict[str, Any] = field(default_factory=dict)

    @property
    def training(self) -> dict[str, Any]:
        """The training summary ({} before the first session ended)."""
        summary = self.data.get("training", {})
        return summary if isinstance(summary, dict) else {}

    @property
    def trained(self) -> bool:
        """The run trained a learned part (False for a team without one: nothing to train)."""
        return bool(self.training.get("trained", False))

    @property
    def episodes_per_s(self) -> float:
        """Episodes per second of the last session."""
        value = self.training.get("episodes_per_s")
        return math.nan if value is None else float(value)

    @property
    def last100(self) -> dict[str, Any]:
        """The learning diagnostics over the last 100 training episodes (`last100_*`)."""
        return {k: v for k, v in self.training.items() if k.startswith("last100_")}


def read_metrics(run_dir: Path) -> RunMetrics:
    """`run_dir/metrics.json` (`RunMetrics({})` when there is none): the one reader of it. A file
    that cannot be read or is not a JSON object (torn, edited by hand) raises ConfigError naming
    it."""
    path = Path(run_dir) / METRICS
    if not path.is_file():
        return RunMetrics()
    try:
        return RunMetrics(read_json(path, "run's metrics.json"))
    except ConfigError as exc:
        raise ConfigError(f"{exc}; delete it to have it rewritten") from None


def log_columns(path: Path, keys: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
    """`read_log(path)` as float arrays, one per column (`keys`: only these; each must be a
    column); {} when the log is missing or holds no complete row."""
    rows = read_log(path)
    if not rows:
        return {}
    names = tuple(rows[0]) if keys is None else keys
    missing = [k for k in names if k not in rows[0]]
    if missing:
        raise ValueError(f"{path}: log.csv has no column(s) {missing}; it has {list(rows[0])}")
    return {k: np.array([float(r[k]) for r in rows]) for k in names}


def restore_log(path: Path, upto: int, fields: tuple[str, ...], record: str | None, expected: range) -> None:
    """On resume: `log.csv` as it was at the checkpoint of episode `upto`. `record` (the log's
    text the checkpoint carries) is written back as it is, so a torn, cut or edited log loses no
    row; without one (a checkpoint written before it carried the log) the log is cut back to the
    rows before `upto` (`cut_log`), and refused (`CheckpointError`, one line) if any row of
    `expected` (the episodes the log had rows for) is missing — never a silent gap."""
    if record is not None:
        header = record.split("\n", 1)[0].rstrip("\r").split(",")
        if header != list(fields):
            raise CheckpointError(f"{path}: the checkpoint's copy of the log has columns {header}, expected {fields}")
        atomic_write(path, lambda tmp: tmp.write_text(record, newline=""))
        return
    data = path.read_bytes() if path.is_file() else b""
    if not data.endswith(b"\n"):  # a last line without its line end is torn, even if it parses
        atomic_write(path, lambda tmp: tmp.write_bytes(data[: data.rfind(b"\n") + 1]))
    logged = {int(float(r["episode"])) for r in read_log(path, upto) if set(r) == set(fields)}
    lost = [e for e in expected if e not in logged]
    if lost:
        raise CheckpointError(
            f"{path}: the rows of episode(s) {lost[:5]}{' …' if len(lost) > 5 else ''} are missing or torn and this "
            f"checkpoint (written before checkpoints carried the log) cannot restore them; restore {path.name} "
            "from a backup, or train a new --out"
        )
    cut_log(path, upto, fields)


def cut_log(path: Path, upto: int, fields: tuple[str, ...]) -> None:
    """Rewrite `log.csv` as its header and the complete rows before episode `upto` (atomic)."""
    rows = [r for r in read_log(path, upto) if set(r) == set(fields)]

    def write(tmp: Path) -> None:
        with tmp.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=fields)
            writer.writeheader()
            writer.writerows(rows)

    atomic_write(path, write)


_HINT = "lower train.lr_actor / train.lr_critic or change the seed, then train a new --out"
REWARD_OVERFLOW = 1e18
"""Rewards beyond this magnitude square past float32's range (3.4e38) in the critic's loss."""


def hint(reward_scale: float | None) -> str:
    """What to change: the reward scale when the episode rewards are huge (their squares overflow
    the float32 losses, whatever the learning rate), else the learning rates or the seed."""
    if reward_scale is not None and not reward_scale <= REWARD_OVERFLOW:
        return (
            f"the episode rewards reach {reward_scale:.3g} in magnitude and their squares overflow float32: "
            "lower scenario.reward.deviation_weight (with train.constraint=lagrangian, train.lagrange_max), "
            "then train a new --out"
        )
    return _HINT


GUARDED = ("critic_loss", "actor_loss", "q_mean", "target_mean")
"""The update statistics the guard checks (the losses and Q values; diagnostics may be NaN)."""


def check_finite_update(
    stats: dict[str, float], lam: float, episode: int, last_good: str, reward_scale: float | None = None
) -> None:
    """Raise NonFiniteError if an update's losses, Q values or λ are NaN or infinite
    (`reward_scale`: the largest |reward| of the chunk, which picks the hint)."""
    for name, v in (*((k, stats[k]) for k in GUARDED if k in stats), ("lambda", lam)):
        if not math.isfinite(v):
            raise NonFiniteError(
                f"training stopped at episode {episode}: {name} is {v} (non-finite); {last_good}; {hint(reward_scale)}"
            )


def check_finite_parameters(
    modules: Mapping[str, torch.nn.Module | None], episode: int, last_good: str, reward_scale: float | None = None
) -> None:
    """Raise NonFiniteError naming the first parameter of `modules` that holds a NaN or infinity
    (one fused L1 norm per tensor; any NaN or ±inf makes the total non-finite)."""
    params = [p.detach() for m in modules.values() if m is not None for p in m.parameters()]
    if not params or math.isfinite(float(torch.stack(torch._foreach_norm(params, 1)).sum())):
        return
    for name, m in modules.items():
        for pname, p in m.named_parameters() if m is not None else ():
            if not bool(torch.isfinite(p.detach()).all()):
                raise NonFiniteError(
                    f"training stopped at episode {episode}: parameter {name}.{pname} is non-finite; "
                    f"{last_good}; {hint(reward_scale)}"
                )
