"""How UAV-side accuracy depends on the compression ratio ω, for a model `marl-uav prepare` built.

`marl-uav probe-ratios WORK_DIR` answers the question behind the table's "accuracy rises with
ω" gate: is a rise (or fall) between two ratios real, or the sampling noise of a 1,000-sample
split, and is it the feature or the training that limits accuracy at a ratio?

- **grid**: the saved model (`model.pt`) scored at every ω of a grid on the DRL-train,
  validation and test splits, with the paired change between neighbouring ratios (samples
  gained / lost and the exact sign test's p-value, `build.paired_change`).
- **retrain** (optional, one entry per ratio set Ω'): the UAV part retrained from the
  full-network snapshot (`after_full.pt`, written by `prepare`) with exactly the robust stage of
  `prepare` (same recipe, seeds and epochs, `train.train_model`) but on Ω' instead of the
  config's Ω. Ω' = one ratio gives a model dedicated to that ratio — the reference for what
  this feature supports there; retraining on the config's own Ω reproduces `model.pt`'s UAV part bit for bit.

Everything is seeded; the dataset and splits come from the work directory's
`prepare_config.yaml`.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch

from marl_uav.inference.build import format_step, paired_change
from marl_uav.inference.config import PrepareConfig, load_prepare_config
from marl_uav.inference.datasets import ImageDataset, read_dataset, split_dataset
from marl_uav.inference.model import SplitResNet, state_hash
from marl_uav.inference.train import (
    CONFIG_FILE,
    MODEL,
    SNAPSHOT,
    _Checkpointer,
    device_features,
    load_model,
    resolve_device,
    torch_threads,
    train_model,
    uav_correct,
)
from marl_uav.logits.table import SPLITS
from marl_uav.schema import ConfigError

DEFAULT_GRID = (0.05, 0.1, 0.2, 0.3, 0.4, 0.55, 0.7, 1.0)


def _check_ratios(ratios: Sequence[float], what: str) -> tuple[float, ...]:
    r = tuple(float(x) for x in ratios)
    if not r:
        raise ConfigError(f"{what}: need at least one ratio")
    if any(not (0.0 < x <= 1.0) for x in r):
        raise ConfigError(f"{what}: every ratio must lie in (0, 1], got {list(r)}")
    if any(b <= a for a, b in zip(r, r[1:])):
        raise ConfigError(f"{what}: ratios must be strictly increasing, got {list(r)}")
    return r


def score_grid(
    model: SplitResNet,
    feats: dict[str, tuple[torch.Tensor, torch.Tensor]],
    grid: tuple[float, ...],
    steps_on: tuple[float, ...],
) -> dict[str, Any]:
    """Per split: UAV accuracy at each ω of `grid`, and the paired change between neighbouring
    ratios of `steps_on` (the ratios the model was trained on)."""
    out: dict[str, Any] = {}
    for name, (z, y) in feats.items():
        correct = {r: uav_correct(model, z, y, r).cpu().numpy() for r in sorted(set(grid) | set(steps_on))}
        out[name] = {
            "accuracy": {f"{r:g}": float(correct[r].mean()) for r in grid},
            "steps": [
                {"from": a, "to": b, **paired_change(correct[a], correct[b])} for a, b in zip(steps_on, steps_on[1:])
            ],
        }
    return out


def probe_ratios(
    work_dir: str | Path,
    grid: Sequence[float] = DEFAULT_GRID,
    retrain: Sequence[Sequence[float]] = (),
    *,
    dataset: ImageDataset | None = None,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Score `model.pt` of `work_dir` over `grid` and, for each ratio set of `retrain`, a UAV part
    retrained on it from `after_full.pt` (see the module docstring). `dataset` overrides reading
    the config's dataset from disk (tests)."""
    wd = Path(work_dir)
    cfg_path = wd / CONFIG_FILE
    if not cfg_path.is_file():
        raise ConfigError(f"{cfg_path} does not exist; pass the work directory `marl-uav prepare` wrote")
    cfg = load_prepare_config(cfg_path)
    grid_t = _check_ratios(grid, "grid")
    sets = [_check_ratios(r, "retrain") for r in retrain]
    snapshot = wd / SNAPSHOT.format(stage="full")
    if sets and not snapshot.is_file():
        raise ConfigError(
            f"{snapshot} does not exist; retraining starts from the full-network snapshot that "
            "`marl-uav prepare` writes after its first stage"
        )
    device = resolve_device(cfg.device)
    ds = dataset if dataset is not None else read_dataset(cfg.dataset, cfg.data_dir)
    parts = split_dataset(ds, cfg.split_sizes, cfg.split_seed)
    with torch_threads(cfg, device):
        model = load_model(wd / MODEL, device)
        model_hash = state_hash(model)
        feats = {
            k: (device_features(model, parts[k].images, device), torch.from_numpy(parts[k].labels).to(device))
            for k in SPLITS
        }
        own = cfg.nonzero_ratios
        rows = [{"model": "model.pt", "trained_on": list(own), "splits": score_grid(model, feats, grid_t, own)}]
        for omegas in sets:
            log(f"retraining the UAV part on Ω∖{{0}} = {list(omegas)} ({cfg.epochs_uav} epochs)")
            retrained = retrain_uav(cfg, parts, snapshot, omegas, log=lambda _m: None)
            rows.append(
                {
                    "model": "retrained",
                    "trained_on": list(omegas),
                    "splits": score_grid(retrained, feats, grid_t, omegas),
                }
            )
    return {
        "work_dir": str(wd),
        "dataset": cfg.dataset,
        "model_hash": model_hash,
        "split_sizes": {k: len(v) for k, v in parts.items()},
        "grid": list(grid_t),
        "rows": rows,
    }


def retrain_uav(
    cfg: PrepareConfig,
    parts: dict[str, ImageDataset],
    snapshot: Path,
    omegas: tuple[float, ...],
    *,
    log: Callable[[str], None] = print,
) -> SplitResNet:
    """`prepare`'s robust UAV stage on Ω∖{0} = `omegas`, from the full-network snapshot: the
    snapshot is written as a checkpoint that resumes at the UAV stage, and `train_model` runs
    from there (no local stage; the device part stays that of the snapshot)."""
    blob = torch.load(snapshot, map_location="cpu", weights_only=True)
    cfg_v = replace(cfg, ratios=(0.0, *omegas), epochs_local=0)
    with tempfile.TemporaryDirectory(prefix="marl_uav_probe_") as tmp:
        _Checkpointer(Path(tmp), cfg_v).save(stage=1, epoch=0, elapsed=0.0, model=blob["state"], optimizer={})
        model, _ = train_model(cfg_v, parts, Path(tmp), progress=False, log=log)
    return model


def format_report(report: dict[str, Any]) -> str:
    """The probe as text: one accuracy table per split, then the steps between trained ratios."""
    grid = report["grid"]
    lines = [f"UAV accuracy (%) over ω, {report['dataset']} ({report['work_dir']}, model {report['model_hash'][:8]}…)"]
    for split in SPLITS:
        n = report["split_sizes"][split]
        lines.append(f"\n{split} ({n} samples)")
        lines.append(f"  {'model (trained on Ω∖{0})':<34}" + "".join(f"{r:>7g}" for r in grid))
        for row in report["rows"]:
            name = f"{row['model']} {row['trained_on']}"
            acc = row["splits"][split]["accuracy"]
            lines.append(f"  {name:<34}" + "".join(f"{100 * acc[f'{r:g}']:>7.2f}" for r in grid))
    lines.append("\nsteps between the ratios each model was trained on (samples gained / lost, sign-test p):")
    for row in report["rows"]:
        for split in SPLITS:
            steps = row["splits"][split]["steps"]
            if steps:
                lines.append(f"  {row['model']} {row['trained_on']} {split}: " + "; ".join(map(format_step, steps)))
    return "\n".join(lines)
