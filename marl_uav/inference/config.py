"""`PrepareConfig`: what `marl-uav prepare` builds and how (typed, frozen, documented).

YAML files under `configs/prepare/` hold values only and are read strictly with
`marl_uav.schema` (unknown keys are errors); `--set key=value` overrides any field. The
defaults are the Fashion-MNIST build that ships inside the package: sized to finish in well
under 20 minutes on 2 CPU cores (see docs/inference.md for the measured cost). The paper's
setting (STL-10, 96×96, standard ResNet-18 widths) is `configs/prepare/stl10.yaml`.

No torch here: importing this module is cheap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from marl_uav.schema import ConfigError, check_finite, load

DatasetName = Literal["fashion-mnist", "stl10", "cifar10"]


@dataclass(frozen=True, kw_only=True)
class PrepareConfig:
    """Dataset, split, model and training settings of one logit-table build."""

    dataset: DatasetName = "fashion-mnist"
    """Which dataset: `fashion-mnist` (default, shipped table), `stl10` (the paper's) or `cifar10`."""
    data_dir: str | None = None
    """Folder holding the dataset files; None = the dataset's default place
    (/usr/share/datasets/fashion-mnist for Fashion-MNIST, ./data otherwise)."""
    classifier_train_size: int = 5000
    """Samples that train the classification model (paper: 5,000)."""
    drl_train_size: int = 5000
    """Samples of the DRL-train split of the table (paper: 5,000)."""
    val_size: int = 1000
    """Samples of the validation split (paper: 1,000)."""
    test_size: int = 1000
    """Samples of the test split (paper: 1,000)."""
    split_seed: int = 0
    """Seed of the permutation that draws the four disjoint splits from the pooled dataset."""
    ratios: tuple[float, ...] = (0.0, 0.2, 0.4, 0.55)
    """Ω, the compression ratios (paper: {0, 0.2, 0.4, 0.55}); the UAV part is trained on, and
    the table holds p^s at, every ratio of Ω∖{0}. Must match the scenario's offload.ratios."""
    widths: tuple[int, int, int, int] = (32, 64, 128, 256)
    """Channel widths of the four ResNet-18 stages (**ours** for Fashion-MNIST: half the
    standard 64-128-256-512, to fit the CPU time budget)."""
    stem: Literal["auto", "small", "imagenet"] = "auto"
    """Stem: `imagenet` (7×7/2 conv + max-pool, inputs ≥ 64 px), `small` (one 3×3 conv, no
    pooling, 28–32 px inputs), or `auto` (by input size)."""
    stem_stride: int = 2
    """Stride of the `small` stem's conv (**ours** 2 for Fashion-MNIST: stage 1 runs at 14×14 and
    z is 7×7 per channel, a quarter of the cost of stride 1 at the same measured accuracy)."""
    local_pool: int = 1
    """The local classifier reads z average-pooled to local_pool × local_pool cells
    (**ours**: 1 = per-channel means, a small early-exit head)."""
    split_act: Literal["relu", "linear", "tanh"] = "tanh"
    """Activation ending the 4th residual block, i.e. of z: `relu` (standard ResNet), `linear`
    (the signed pre-activation) or `tanh` (bounded). **(ours)** tanh: with ReLU (or linear)
    features the top ~15 % of entries carry all the information and UAV accuracy is flat for
    ω ≥ 0.2; a bounded z moves that saturation to ω ≈ 0.3–0.4 (measured, docs/inference.md)."""
    epochs_full: int = 24
    """Stage 1: epochs training the whole network end to end (uncompressed)."""
    epochs_uav: int = 10
    """Stage 2: epochs fine-tuning the UAV part on compressed features, a random ratio of
    Ω∖{0} per sample (device part frozen)."""
    epochs_local: int = 30
    """Stage 3: epochs training the local classifier on the frozen device features."""
    batch_size: int = 128
    """Mini-batch size of every stage."""
    lr: float = 0.05
    """Peak learning rate of SGD (momentum 0.9, cosine decay per stage); stages 2 and 3 use
    lr/5 and Adam at lr/50 respectively (see marl_uav.inference.train)."""
    weight_decay: float = 5e-4
    """L2 weight decay of the SGD stages."""
    augment: bool = True
    """Stage 1 data augmentation: random shifts of up to 2 px, horizontal flips."""
    device: Literal["auto", "cpu", "cuda"] = "auto"
    """Torch device, resolved at run time (auto = cuda if available, else cpu)."""
    threads: int = 1
    """torch intra-op threads on CPU (0 = torch's default). **(ours)** 1: on shared cores two
    threads slow an epoch down by an order of magnitude whenever another process holds a core;
    one thread degrades gracefully (docs/inference.md)."""
    seed: int = 0
    """Seed of weight init, batch order, augmentation and ratio draws."""

    def __post_init__(self) -> None:
        check_finite(self)
        for name in ("split_seed", "seed"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name}: must be >= 0, got {getattr(self, name)}")
        for name in ("classifier_train_size", "drl_train_size", "val_size", "test_size"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}: must be >= 1, got {getattr(self, name)}")
        r = self.ratios
        if len(r) < 2 or r[0] != 0.0 or any(not (0 <= x <= 1) for x in r):
            raise ConfigError(f"ratios: Ω must start with 0, hold a ratio > 0 and lie in [0, 1], got {r}")
        if any(b <= a for a, b in zip(r, r[1:])):
            raise ConfigError(f"ratios: Ω must be strictly increasing, got {r}")
        if any(w < 1 for w in self.widths):
            raise ConfigError(f"widths: every stage width must be >= 1, got {self.widths}")
        if self.stem_stride not in (1, 2):
            raise ConfigError(f"stem_stride: 1 or 2, got {self.stem_stride}")
        if self.local_pool < 1:
            raise ConfigError(f"local_pool: must be >= 1, got {self.local_pool}")
        for name in ("epochs_full", "epochs_uav", "epochs_local"):
            if getattr(self, name) < 0:
                raise ConfigError(f"{name}: must be >= 0, got {getattr(self, name)}")
        if self.batch_size < 1:
            raise ConfigError(f"batch_size: must be >= 1, got {self.batch_size}")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise ConfigError(f"lr: must be a positive number, got {self.lr}")
        if not (math.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise ConfigError(f"weight_decay: must be >= 0, got {self.weight_decay}")
        if self.threads < 0:
            raise ConfigError(f"threads: must be >= 0, got {self.threads}")

    @property
    def split_sizes(self) -> tuple[int, int, int, int]:
        """(classifier_train, drl_train, val, test)."""
        return (self.classifier_train_size, self.drl_train_size, self.val_size, self.test_size)

    @property
    def nonzero_ratios(self) -> tuple[float, ...]:
        """Ω∖{0}: the ratios of the table's p^s axis."""
        return self.ratios[1:]


CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs" / "prepare"
"""configs/prepare/ of a source checkout."""


def default_config_path(dataset: str) -> Path | None:
    """configs/prepare/<dataset>.yaml if this is a source checkout holding it."""
    p = CONFIG_DIR / f"{dataset.replace('-', '_')}.yaml"
    return p if p.is_file() else None


def load_prepare_config(path: str | Path | None = None, overrides: list[str] | None = None) -> PrepareConfig:
    """Read a PrepareConfig from YAML (or the defaults) with `--set` overrides."""
    return load(PrepareConfig, path, overrides)
