"""Training the split model in three stages, resumable, then building the logit table.

1. `full`: the whole network end to end on the classifier-train split (uncompressed), SGD with
   momentum and a per-step cosine schedule, optional shift/flip augmentation.
2. `uav`: the device part is frozen; the UAV part is fine-tuned on φ(ψ(z, ω), ω) with a random
   ratio of Ω∖{0} drawn per sample, so it is robust to every ratio and accuracy rises with ω.
3. `local`: the local classifier (3 FC layers, width 128) on the frozen device features.

Every epoch ends with a checkpoint (`checkpoint.pt` in the work directory, written then renamed);
a rerun with the same config resumes after the last finished epoch and, because every random
draw is seeded by (seed, stage, epoch), produces the same model as an uninterrupted run. All
files are loaded with `torch.load(weights_only=True)`.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from marl_uav.inference.build import build_table
from marl_uav.inference.compression import compress
from marl_uav.inference.config import PrepareConfig
from marl_uav.inference.datasets import ImageDataset, read_dataset, split_dataset
from marl_uav.inference.model import ModelSpec, SplitResNet, state_hash
from marl_uav.machine import machine
from marl_uav.outputs import check_creatable, removed_on_failure
from marl_uav.schema import ConfigError, dump_yaml, to_dict
from marl_uav.torchio import torch_save_atomic

STAGES = ("full", "uav", "local")
CHECKPOINT = "checkpoint.pt"
MODEL = "model.pt"
CONFIG_FILE = "prepare_config.yaml"
SNAPSHOT = "after_{stage}.pt"
"""After each finished stage, a snapshot of the model (spec + state) for inspection and probes."""
EVAL_BATCH = 500


def resolve_device(spec: str) -> torch.device:
    """`auto` -> cuda if available else cpu; `cuda` without a GPU is an error."""
    if spec == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if spec == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device: cuda was asked for but torch sees no CUDA device; use auto or cpu")
    return torch.device(spec)


@contextmanager
def torch_threads(cfg: PrepareConfig, device: torch.device) -> Iterator[None]:
    """Use `cfg.threads` torch threads on the CPU (0 = torch's default), restored afterwards."""
    before = torch.get_num_threads()
    if cfg.threads and device.type == "cpu":
        torch.set_num_threads(cfg.threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _gen(seed: int, stage: int, epoch: int) -> torch.Generator:
    g = torch.Generator()
    g.manual_seed(int(np.random.SeedSequence([seed, stage, epoch]).generate_state(1)[0]))
    return g


def _augment(x: torch.Tensor, g: torch.Generator, pad: int = 2) -> torch.Tensor:
    """Per-sample random shift (zero padding) of up to `pad` px and horizontal flip."""
    n, _, h, w = x.shape
    xp = F.pad(x, (pad, pad, pad, pad))
    dy = torch.randint(0, 2 * pad + 1, (n,), generator=g)
    dx = torch.randint(0, 2 * pad + 1, (n,), generator=g)
    rows = (torch.arange(h)[None, :] + dy[:, None]).to(x.device)
    cols = (torch.arange(w)[None, :] + dx[:, None]).to(x.device)
    flip = torch.rand(n, generator=g) < 0.5
    cols = torch.where(flip[:, None].to(x.device), cols.flip(1), cols)
    ar = torch.arange(n, device=x.device)[:, None, None]
    out = xp.permute(0, 2, 3, 1)[ar, rows[:, :, None], cols[:, None, :]]  # (N, H, W, C)
    return out.permute(0, 3, 1, 2).contiguous()


def _cosine(base: float, step: int, total: int) -> float:
    return base * 0.5 * (1.0 + math.cos(math.pi * min(step, total) / max(total, 1)))


@dataclass
class PrepareResult:
    """What `prepare` produced."""

    table_path: Path
    model_path: Path
    train_seconds: float
    table_seconds: float
    provenance: dict[str, Any]


def save_model(model: SplitResNet, path: Path, extra: dict[str, Any]) -> None:
    """model.pt: the spec, the weights and the feature shape (weights_only-loadable)."""
    torch_save_atomic(
        {
            "spec": model.spec.to_json(),
            "state": model.state_dict(),
            "feature_shape": list(model.feature_shape),
            "extra": json.dumps(extra, sort_keys=True),
        },
        path,
    )


def load_model(path: str | Path, device: torch.device | str = "cpu") -> SplitResNet:
    """Rebuild the SplitResNet saved by `save_model` (eval mode)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"model file {path} does not exist; `marl-uav prepare` writes it")
    blob = torch.load(path, map_location=device, weights_only=True)
    model = SplitResNet(ModelSpec.from_json(blob["spec"]))
    model.load_state_dict(blob["state"])
    return model.to(device).eval()


@torch.no_grad()
def device_features(model: SplitResNet, images: np.ndarray, device: torch.device) -> torch.Tensor:
    """z for every image (eval mode), batched, on `device`."""
    model.eval()
    out = []
    for i in range(0, len(images), EVAL_BATCH):
        x = torch.from_numpy(images[i : i + EVAL_BATCH]).to(device)
        out.append(model.features(x))
    return torch.cat(out) if out else torch.empty(0, *model.feature_shape, device=device)


@torch.no_grad()
def correct_mask(logits_fn: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Per sample, whether argmax of `logits_fn` equals the label (bool, batched, on x's device)."""
    out = [logits_fn(x[i : i + EVAL_BATCH]).argmax(1) == y[i : i + EVAL_BATCH] for i in range(0, len(x), EVAL_BATCH)]
    return torch.cat(out) if out else torch.zeros(0, dtype=torch.bool, device=x.device)


def uav_correct(model: SplitResNet, z: torch.Tensor, y: torch.Tensor, omega: float) -> torch.Tensor:
    """`correct_mask` of the UAV part on φ(ψ(z, ω))."""
    return correct_mask(lambda zb: model.uav_logits(compress(zb, omega)), z, y)


def _accuracy(logits_fn: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor, y: torch.Tensor) -> float:
    return int(correct_mask(logits_fn, x, y).sum()) / max(len(x), 1)


def _uav_accuracy(model: SplitResNet, z: torch.Tensor, y: torch.Tensor, omega: float) -> float:
    return int(uav_correct(model, z, y, omega).sum()) / max(len(z), 1)


class _Checkpointer:
    def __init__(self, work_dir: Path, cfg: PrepareConfig) -> None:
        self.path = work_dir / CHECKPOINT
        self.cfg_json = json.dumps(to_dict(cfg), sort_keys=True)

    def load(self) -> dict[str, Any] | None:
        if not self.path.is_file():
            return None
        blob: dict[str, Any] = torch.load(self.path, map_location="cpu", weights_only=True)
        if blob.get("config") != self.cfg_json:
            raise ConfigError(
                f"{self.path} was written by a different prepare config; resume with the same "
                "settings, or pass --restart (or another --work-dir) to start over"
            )
        return blob

    def save(self, **fields: Any) -> None:
        torch_save_atomic({"config": self.cfg_json, **fields}, self.path)


ONEDNN_MIN_STEM_WIDTH = 8
"""The narrowest stem (`widths[0]`) trained with oneDNN. oneDNN's convolution backward (MKL-DNN
3.x in torch 2.13, AVX2 code path) corrupts the heap when the stem conv writes 2–7 channels and its
input is in channels_last layout — which every augmented 1-channel batch is (for C = 1 the
NHWC→NCHW permute is already "contiguous", so torch keeps its channels_last strides). Measured on
an AMD EPYC (AVX2, no AVX-512): stems of 2–7 abort or segfault, 1 and 8–33 pass, under glibc's
malloc checker too; later stages of width 4 pass; the standard layout passes at every width."""


def uses_onednn(widths: tuple[int, ...], device: torch.device) -> bool:
    """Whether `train_model` trains a model of these stage widths with oneDNN: always on a GPU and
    for stems of at least `ONEDNN_MIN_STEM_WIDTH`; a narrower stem trains on torch's native CPU
    convolutions instead (slower, but it cannot crash the process)."""
    return device.type != "cpu" or widths[0] >= ONEDNN_MIN_STEM_WIDTH


@contextmanager
def conv_backend(widths: tuple[int, ...], device: torch.device, log: Callable[[str], None]) -> Iterator[None]:
    """oneDNN on or off for the training of a model with these widths (`uses_onednn`), restored after."""
    if uses_onednn(widths, device):
        yield
        return
    log(
        f"stem width {widths[0]} < {ONEDNN_MIN_STEM_WIDTH}: training with torch's native CPU "
        "convolutions (oneDNN's backward corrupts memory at this width on AVX2 CPUs)"
    )
    # only the enabled flag (`mkldnn.flags()` would also reset TF32 and fp32 precision, and warn)
    before = torch.backends.mkldnn.set_flags(False, _fp32_precision=None)[0]
    try:
        yield
    finally:
        torch.backends.mkldnn.set_flags(before, _fp32_precision=None)


def train_model(
    cfg: PrepareConfig,
    parts: dict[str, ImageDataset],
    work_dir: Path,
    *,
    progress: bool = True,
    on_epoch: Callable[[str, int], None] | None = None,
    log: Callable[[str], None] = print,
) -> tuple[SplitResNet, float]:
    """Run (or resume) the three stages; returns the trained model (eval mode) and the total
    training wall time in seconds, summed over interrupted runs. A stem narrower than
    `ONEDNN_MIN_STEM_WIDTH` trains without oneDNN (`conv_backend`)."""
    with conv_backend(cfg.widths, resolve_device(cfg.device), log):
        return _train_stages(cfg, parts, work_dir, progress=progress, on_epoch=on_epoch, log=log)


def _train_stages(
    cfg: PrepareConfig,
    parts: dict[str, ImageDataset],
    work_dir: Path,
    *,
    progress: bool,
    on_epoch: Callable[[str, int], None] | None,
    log: Callable[[str], None],
) -> tuple[SplitResNet, float]:
    device = resolve_device(cfg.device)
    train, val = parts["classifier_train"], parts["val"]
    _, c, h, w = train.images.shape
    spec = ModelSpec(
        in_channels=c,
        num_classes=train.num_classes,
        height=h,
        width=w,
        widths=cfg.widths,
        stem=cfg.stem,
        stem_stride=cfg.stem_stride,
        local_pool=cfg.local_pool,
        split_act=cfg.split_act,
    )
    torch.manual_seed(cfg.seed)
    model = SplitResNet(spec).to(device)
    x_all = train.images.astype(np.float64) / 255.0
    mean = x_all.mean(axis=(0, 2, 3))
    std = x_all.std(axis=(0, 2, 3)) + 1e-6
    model.mean.copy_(torch.tensor(mean, dtype=torch.float32).view(1, c, 1, 1))
    model.std.copy_(torch.tensor(std, dtype=torch.float32).view(1, c, 1, 1))

    ckpt = _Checkpointer(work_dir, cfg)
    state = ckpt.load()
    stage_idx, epoch0, elapsed = 0, 0, 0.0
    opt_state: dict[str, Any] | None = None
    if state is not None:
        model.load_state_dict(state["model"])
        stage_idx, epoch0, elapsed = int(state["stage"]), int(state["epoch"]), float(state["elapsed"])
        opt_state = state["optimizer"]
        where = STAGES[stage_idx] if stage_idx < len(STAGES) else "done"
        log(f"resuming from {ckpt.path}: stage {where}, epoch {epoch0}, {elapsed:.0f} s trained")

    x_tr = torch.from_numpy(train.images).to(device)
    y_tr = torch.from_numpy(train.labels).to(device)
    x_va = torch.from_numpy(val.images).to(device)
    y_va = torch.from_numpy(val.labels).to(device)
    n = len(train)
    bs = cfg.batch_size
    steps = math.ceil(n / bs)
    ratios = torch.tensor(cfg.nonzero_ratios, dtype=torch.float32)
    epochs = {"full": cfg.epochs_full, "uav": cfg.epochs_uav, "local": cfg.epochs_local}
    z_tr: torch.Tensor | None = None
    z_va: torch.Tensor | None = None

    for si in range(stage_idx, len(STAGES)):
        stage = STAGES[si]
        total_epochs = epochs[stage]
        start_epoch = epoch0 if si == stage_idx else 0
        if start_epoch >= total_epochs:
            continue
        if stage == "full":
            params = list(model.parameters())
            opt: torch.optim.Optimizer = torch.optim.SGD(
                params, lr=cfg.lr, momentum=0.9, nesterov=True, weight_decay=cfg.weight_decay
            )
            base_lr = cfg.lr
        elif stage == "uav":
            params = list(model.uav_part.parameters())
            opt = torch.optim.SGD(params, lr=cfg.lr / 5, momentum=0.9, nesterov=True, weight_decay=cfg.weight_decay)
            base_lr = cfg.lr / 5
        else:
            params = list(model.local_head.parameters())
            opt = torch.optim.Adam(params, lr=cfg.lr / 50)
            base_lr = cfg.lr / 50
        if opt_state and si == stage_idx:
            opt.load_state_dict(opt_state)
        if stage != "full" and z_tr is None:
            z_tr = device_features(model, train.images, device)
            z_va = device_features(model, val.images, device)
        for epoch in range(start_epoch, total_epochs):
            t0 = time.perf_counter()
            g = _gen(cfg.seed, si, epoch)
            perm = torch.randperm(n, generator=g).to(device)
            if stage == "full":
                model.train()
            else:
                model.eval()
                (model.uav_part if stage == "uav" else model.local_head).train()
            loss_sum, correct = 0.0, 0
            bar = tqdm(
                range(steps),
                desc=f"{stage} {epoch + 1}/{total_epochs}",
                disable=not progress,
                leave=False,
                unit="batch",
            )
            for b in bar:
                step = epoch * steps + b
                for group in opt.param_groups:
                    group["lr"] = _cosine(base_lr, step, total_epochs * steps)
                idx = perm[b * bs : (b + 1) * bs]
                y = y_tr[idx]
                if stage == "full":
                    xb = x_tr[idx]
                    if cfg.augment:
                        xb = _augment(xb, g)
                    logits = model(xb)
                elif stage == "uav":
                    assert z_tr is not None
                    omega = ratios[torch.randint(0, len(ratios), (len(idx),), generator=g)]
                    logits = model.uav_logits(compress(z_tr[idx], omega.to(device)))
                else:
                    assert z_tr is not None
                    logits = model.local_logits(z_tr[idx])
                loss = F.cross_entropy(logits, y)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                loss_sum += float(loss.detach()) * len(idx)
                correct += int((logits.argmax(1) == y).sum())
                bar.set_postfix(loss=f"{loss_sum / min((b + 1) * bs, n):.3f}")
            bar.close()
            model.eval()
            if stage == "full":
                val_msg = f"val acc {_accuracy(model, x_va, y_va):.4f}"
            elif stage == "uav":
                assert z_va is not None
                zv = z_va
                accs = [_uav_accuracy(model, zv, y_va, r) for r in cfg.nonzero_ratios]
                val_msg = "val acc " + " ".join(f"ω={r:g}:{a:.4f}" for r, a in zip(cfg.nonzero_ratios, accs))
            else:
                assert z_va is not None
                val_msg = f"val acc {_accuracy(model.local_logits, z_va, y_va):.4f}"
            elapsed += time.perf_counter() - t0
            log(
                f"[{stage} {epoch + 1}/{total_epochs}] loss {loss_sum / n:.4f} train acc "
                f"{correct / n:.4f} {val_msg} ({time.perf_counter() - t0:.1f} s, total {elapsed:.0f} s)"
            )
            nxt_stage, nxt_epoch = (si, epoch + 1) if epoch + 1 < total_epochs else (si + 1, 0)
            ckpt.save(
                stage=nxt_stage,
                epoch=nxt_epoch,
                elapsed=elapsed,
                model=model.state_dict(),
                optimizer=opt.state_dict() if nxt_stage == si else {},
            )
            if nxt_stage != si:  # a snapshot of the model after each stage, for inspection
                snapshot = work_dir / SNAPSHOT.format(stage=stage)
                torch_save_atomic({"spec": spec.to_json(), "state": model.state_dict()}, snapshot)
            if on_epoch is not None:
                on_epoch(stage, epoch + 1)
        opt_state = None
    model.eval()
    return model, elapsed


def prepare(
    cfg: PrepareConfig,
    out: str | Path,
    *,
    work_dir: str | Path | None = None,
    dataset: ImageDataset | None = None,
    progress: bool = True,
    restart: bool = False,
    on_epoch: Callable[[str, int], None] | None = None,
    log: Callable[[str], None] = print,
) -> PrepareResult:
    """Read and split the dataset, train (or resume), save the model, write the logit table.

    `dataset` overrides reading `cfg.dataset` from disk (tests use synthetic images). The work
    directory (default: `<out without .npz>_work/`) holds checkpoint.pt, model.pt and the
    resolved config.
    """
    t_start = time.perf_counter()
    load_start = os.getloadavg()[0]
    out = Path(out)
    check_creatable(out, directory=False)
    ds = dataset if dataset is not None else read_dataset(cfg.dataset, cfg.data_dir)
    parts = split_dataset(ds, cfg.split_sizes, cfg.split_seed)
    device = resolve_device(cfg.device)
    wd = Path(work_dir) if work_dir is not None else out.with_name(out.stem + "_work")
    check_creatable(wd, what="--work-dir")
    with removed_on_failure(wd, keep=(CHECKPOINT, MODEL)):  # a failed prepare keeps only what resumes
        wd.mkdir(parents=True, exist_ok=True)
        if restart:
            for name in (CHECKPOINT, MODEL):
                (wd / name).unlink(missing_ok=True)
        dump_yaml(cfg, wd / CONFIG_FILE)
        with torch_threads(cfg, device):
            res = _prepare(cfg, out, wd, ds, parts, device, dataset is None, progress, on_epoch, log)
    log(
        f"prepare took {time.perf_counter() - t_start:.0f} s wall (load average "
        f"{load_start:.2f} at start, {os.getloadavg()[0]:.2f} at end)"
    )
    return res


def _prepare(
    cfg: PrepareConfig,
    out: Path,
    wd: Path,
    ds: ImageDataset,
    parts: dict[str, ImageDataset],
    device: torch.device,
    from_disk: bool,
    progress: bool,
    on_epoch: Callable[[str, int], None] | None,
    log: Callable[[str], None],
) -> PrepareResult:
    log(
        f"prepare {cfg.dataset}: {len(ds)} images {tuple(ds.images.shape[1:])}, splits "
        + ", ".join(f"{k}={len(v)}" for k, v in parts.items())
        + f", device {device}, torch threads {torch.get_num_threads()}"
    )
    model, train_s = train_model(cfg, parts, wd, progress=progress, on_epoch=on_epoch, log=log)
    model_path = wd / MODEL
    save_model(model, model_path, {"train_seconds": train_s})
    t0 = time.perf_counter()
    table = build_table(
        model,
        {k: parts[k] for k in ("drl_train", "val", "test")},
        cfg.nonzero_ratios,
        device=device,
        provenance={
            "dataset": cfg.dataset if from_disk else ds.name,
            "classes": list(ds.classes),
            "split_seed": cfg.split_seed,
            "split_sizes": dict(zip(("classifier_train", "drl_train", "val", "test"), cfg.split_sizes)),
            "model_hash": state_hash(model),
            "model_spec": model.spec.to_json(),
            "feature_shape": list(model.feature_shape),
            "feature_dim": model.feature_dim,
            "train_seconds": round(train_s, 1),
            "device": str(device),
            "torch_threads": torch.get_num_threads(),
            "machine": machine(),
            "onednn": uses_onednn(cfg.widths, device),
            "torch_version": torch.__version__,
            "prepare_config": to_dict(cfg),
        },
    )
    table_s = time.perf_counter() - t0
    table.provenance["table_seconds"] = round(table_s, 1)
    table.provenance["load_average_1min_end"] = round(os.getloadavg()[0], 2)
    table.save(out)
    log(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB) and {model_path}")
    return PrepareResult(out, model_path, train_s, table_s, dict(table.provenance))
