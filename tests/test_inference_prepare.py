"""A tiny end-to-end `prepare` on synthetic images (seconds): the table matches live inference
of the saved model (parity), training resumes after an interrupt to the same model, and the
config/CLI plumbing is strict."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from marl_uav.cli import main
from marl_uav.inference.build import infer_split
from marl_uav.inference.config import CONFIG_DIR, PrepareConfig, load_prepare_config
from marl_uav.inference.datasets import ImageDataset, read_dataset, split_dataset
from marl_uav.inference.model import state_hash
from marl_uav.inference.train import (
    ONEDNN_MIN_STEM_WIDTH,
    conv_backend,
    load_model,
    prepare,
    resolve_device,
    uses_onednn,
)
from marl_uav.logits.table import LogitTable
from marl_uav.schema import ConfigError
from tests.test_inference_datasets import write_idx

TINY = [
    "classifier_train_size=120",
    "drl_train_size=40",
    "val_size=20",
    "test_size=20",
    "widths=[8,8,8,8]",
    "epochs_full=2",
    "epochs_uav=1",
    "epochs_local=2",
    "batch_size=32",
    "threads=1",
    "device=cpu",
]


def _blobs(n: int, side: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A learnable toy task: class c lights up cell c of a 3×4 grid, plus noise."""
    rng = np.random.default_rng(seed)
    y = rng.integers(0, 10, size=n)
    x = rng.integers(0, 60, size=(n, side, side)).astype(np.int64)
    cell = side // 4
    for i, c in enumerate(y):
        r, k = divmod(int(c), 4)
        x[i, r * cell : (r + 1) * cell, k * cell : (k + 1) * cell] += 180
    return np.clip(x, 0, 255).astype(np.uint8), y.astype(np.uint8)


def write_toy_fashion_mnist(data: Path) -> Path:
    """260 toy 28×28 images as Fashion-MNIST's four IDX files (200 train, 60 test) in `data`."""
    data.mkdir(parents=True)
    x, y = _blobs(260, 28)
    write_idx(data / "train-images-idx3-ubyte.gz", x[:200])
    write_idx(data / "train-labels-idx1-ubyte.gz", y[:200])
    write_idx(data / "t10k-images-idx3-ubyte.gz", x[200:])
    write_idx(data / "t10k-labels-idx1-ubyte.gz", y[200:])
    return data


def _tiny_cfg() -> PrepareConfig:
    return load_prepare_config(None, TINY)


def _toy(n: int = 200, side: int = 12) -> ImageDataset:
    x, y = _blobs(n, side)
    classes = tuple(str(i) for i in range(10))
    return ImageDataset("toy", x[:, None], y.astype(np.int64), classes)


def test_prepare_cli_end_to_end_and_parity(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = write_toy_fashion_mnist(tmp_path / "fm")
    out = tmp_path / "table.npz"
    args = ["prepare", "--dataset", "fashion-mnist", "--data-dir", str(data), "--out", str(out), "--no-progress"]
    for s in TINY:
        args += ["--set", s]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "test (20 samples)" in printed and "feature_dim: 392" in printed
    table = LogitTable.load(out)
    prov = table.provenance
    assert prov["dataset"] == "fashion-mnist" and prov["feature_dim"] == 8 * 7 * 7
    assert prov["split_seed"] == 0 and table.ratios == (0.2, 0.4, 0.55)
    assert set(prov["metrics"]["test"]) >= {"local_accuracy", "uav_accuracy", "local_entropy_auroc"}
    # parity: the table holds what the saved model computes live on the same samples
    model = load_model(tmp_path / "table_work" / "model.pt")
    assert state_hash(model) == prov["model_hash"]
    parts = split_dataset(read_dataset("fashion-mnist", data), (120, 40, 20, 20), seed=0)
    for name in ("drl_train", "test"):
        p_local, p_uav = infer_split(model, parts[name].images, table.ratios, "cpu")
        s = table.split(name)
        np.testing.assert_array_equal(s.labels_S, parts[name].labels)
        np.testing.assert_allclose(s.p_local_SC, p_local, atol=1e-3)
        np.testing.assert_allclose(s.p_uav_SRC, p_uav, atol=1e-3)
    # rerun = resume from the finished checkpoint: no retraining, same model
    assert main(args) == 0
    assert "resuming" in capsys.readouterr().out
    assert LogitTable.load(out).provenance["model_hash"] == prov["model_hash"]


def test_prepare_missing_data_dir_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "none"
    assert main(["prepare", "--data-dir", str(missing), "--out", str(tmp_path / "t.npz")]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and "apt-get install dataset-fashion-mnist" in err
    assert not (tmp_path / "t_work").exists()  # nothing written before the data is found


class _Stop(Exception):
    pass


def test_resume_after_interrupt_gives_the_same_model(tmp_path: Path) -> None:
    cfg = _tiny_cfg()
    ds = _toy()
    ref = prepare(cfg, tmp_path / "a.npz", dataset=ds, progress=False, log=lambda s: None)

    seen: list[tuple[str, int]] = []

    def stop_after_first(stage: str, epoch: int) -> None:
        seen.append((stage, epoch))
        if len(seen) == 2:  # interrupt after the 2nd epoch's checkpoint (end of stage "full")
            raise _Stop

    with pytest.raises(_Stop):
        prepare(cfg, tmp_path / "b.npz", dataset=ds, progress=False, on_epoch=stop_after_first, log=lambda s: None)
    assert (tmp_path / "b_work" / "checkpoint.pt").is_file() and not (tmp_path / "b.npz").exists()
    logs: list[str] = []
    res = prepare(cfg, tmp_path / "b.npz", dataset=ds, progress=False, log=logs.append)
    assert any("resuming" in m and "stage uav" in m for m in logs)
    assert res.provenance["model_hash"] == ref.provenance["model_hash"]
    a, b = LogitTable.load(ref.table_path), LogitTable.load(res.table_path)
    np.testing.assert_array_equal(a.split("test").p_uav_SRC, b.split("test").p_uav_SRC)
    # a checkpoint written by another config is not silently reused
    other = load_prepare_config(None, [*TINY, "lr=0.01"])
    with pytest.raises(ConfigError, match="different prepare config"):
        prepare(other, tmp_path / "b.npz", dataset=ds, progress=False, log=lambda s: None)


def test_prepare_config_yaml_and_overrides() -> None:
    cfg = load_prepare_config(CONFIG_DIR / "fashion_mnist.yaml")
    assert cfg.dataset == "fashion-mnist" and cfg.split_sizes == (5000, 5000, 1000, 1000)
    assert cfg.nonzero_ratios == (0.2, 0.4, 0.55)
    stl = load_prepare_config(CONFIG_DIR / "stl10.yaml")
    assert stl.dataset == "stl10" and stl.widths == (64, 128, 256, 512)
    assert load_prepare_config(None, ["epochs_full=3"]).epochs_full == 3
    with pytest.raises(ConfigError, match="unknown config key"):
        load_prepare_config(None, ["epoch=3"])
    with pytest.raises(ConfigError, match="ratios"):
        load_prepare_config(None, ["ratios=[0.2, 0.4]"])
    with pytest.raises(ConfigError, match="dataset"):
        load_prepare_config(None, ["dataset=mnist"])


def test_resolve_device() -> None:
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto").type in ("cpu", "cuda")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="no CUDA device"):
            resolve_device("cuda")


def test_cli_help_lists_prepare_and_table(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["prepare", "--help"])
    assert "--data-dir" in capsys.readouterr().out
    json.dumps(PrepareConfig().__dict__)  # the config is plain data


def test_stem_narrower_than_onednn_handles_trains_without_onednn() -> None:
    assert uses_onednn(PrepareConfig().widths, torch.device("cpu"))  # the default keeps oneDNN
    assert uses_onednn((ONEDNN_MIN_STEM_WIDTH, 4, 4, 4), torch.device("cpu"))  # only the stem matters
    assert not uses_onednn((ONEDNN_MIN_STEM_WIDTH - 1, 8, 8, 8), torch.device("cpu"))
    with conv_backend((4, 8, 8, 8), torch.device("cpu"), log=lambda s: None):
        assert not torch.backends.mkldnn.enabled
    assert torch.backends.mkldnn.enabled  # restored


@pytest.mark.slow
def test_narrow_stem_prepare_does_not_crash(tmp_path: Path) -> None:
    """The AVX2 crash's own reproducer (a 4-wide stem, augmented 1-channel batches), in a child
    process under glibc's malloc checker where it exists, so a regression fails this test (by
    name, with the child's exit status) instead of corrupting the test process."""
    data = write_toy_fashion_mnist(tmp_path / "fm")
    sets = [s for s in TINY if not s.startswith("widths=")] + ["widths=[4,8,8,8]", "augment=true"]
    args = [sys.executable, "-m", "marl_uav.cli", "prepare", "--dataset", "fashion-mnist", "--data-dir", str(data)]
    args += ["--out", str(tmp_path / "t.npz"), "--no-progress", *(a for s in sets for a in ("--set", s))]
    env = dict(os.environ)
    checker = Path("/lib/x86_64-linux-gnu/libc_malloc_debug.so.0")
    if checker.exists():
        env.update(LD_PRELOAD=str(checker), GLIBC_TUNABLES="glibc.malloc.check=3")
    p = subprocess.run(args, capture_output=True, text=True, env=env, timeout=300, cwd=Path(__file__).parents[1])
    assert p.returncode == 0, f"exit {p.returncode}: {p.stderr[-2000:]}"
    assert "native CPU convolutions" in p.stdout
    assert LogitTable.load(tmp_path / "t.npz").provenance["onednn"] is False
