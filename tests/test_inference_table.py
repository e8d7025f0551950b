"""Logit-table validation messages, the `marl-uav table` command, and the shipped table's
quality: it is the environment's default, UAV accuracy beats local by ≥ 5 points at ω = 0.55,
local entropy flags local errors (AUROC ≥ 0.8), and — a known gap, marked xfail — UAV accuracy
does not rise from ω = 0.4 to 0.55 on the test split."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from marl_uav.cli import main
from marl_uav.config import OffloadConfig
from marl_uav.inference.build import auroc, table_metrics
from marl_uav.logits.resolve import resolve_table
from marl_uav.logits.synthetic import synthetic_table
from marl_uav.logits.table import (
    TABLE_VERSION,
    LogitSplit,
    LogitTable,
    TableError,
    shipped_table_path,
)


def _small() -> LogitTable:
    return synthetic_table(samples_per_split=50, seed=1)


def test_validation_rejects_wrong_shapes() -> None:
    t = _small()
    s = t.splits["test"]
    bad = replace(t, splits={**t.splits, "test": LogitSplit(s.labels_S, s.p_local_SC, s.p_uav_SRC[:, :2])})
    with pytest.raises(TableError, match="p_uav has 2 ratios, the table lists 3"):
        bad.validate()
    bad = replace(t, splits={**t.splits, "test": LogitSplit(s.labels_S[:-1], s.p_local_SC, s.p_uav_SRC)})
    with pytest.raises(TableError, match="sample counts differ"):
        bad.validate()
    bad = replace(t, splits={**t.splits, "test": LogitSplit(s.labels_S, s.p_local_SC[:, None], s.p_uav_SRC)})
    with pytest.raises(TableError, match=r"expected labels \(S,\), p_local \(S, C\)"):
        bad.validate()


def test_validation_rejects_rows_not_summing_to_one() -> None:
    t = _small()
    s = t.splits["val"]
    p = s.p_local_SC.copy()
    p[3] *= 0.5
    bad = replace(t, splits={**t.splits, "val": LogitSplit(s.labels_S, p, s.p_uav_SRC)})
    with pytest.raises(TableError, match="p_local rows must sum to 1.*1 do not"):
        bad.validate()


def test_validation_rejects_version_mismatch(tmp_path: Path) -> None:
    t = _small()
    path = replace(t, provenance={**t.provenance, "table_version": TABLE_VERSION}).save(tmp_path / "t.npz")
    assert LogitTable.load(path).provenance["table_version"] == TABLE_VERSION
    old = replace(t, provenance={**t.provenance, "table_version": TABLE_VERSION + 1})
    with pytest.raises(TableError, match=f"table version {TABLE_VERSION + 1}.*rebuild it"):
        old.validate()


def test_auroc_matches_pairwise_definition() -> None:
    rng = np.random.default_rng(0)
    s = rng.integers(0, 5, size=60).astype(float)  # many ties
    pos = rng.random(60) < 0.3
    pairs = [(a > b) + 0.5 * (a == b) for a in s[pos] for b in s[~pos]]
    assert auroc(s, pos) == pytest.approx(float(np.mean(pairs)))
    assert auroc(np.arange(4.0), np.array([False, False, True, True])) == 1.0
    assert np.isnan(auroc(np.arange(3.0), np.zeros(3, bool)))


def test_table_cli_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _small().save(tmp_path / "t.npz")
    assert main(["table", str(path), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ratios"] == [0.2, 0.4, 0.55]
    assert set(report["provenance"]["metrics"]) == {"drl_train", "val", "test"}
    steps = report["provenance"]["metrics"]["test"]["uav_ratio_steps"]
    assert [(s["from"], s["to"]) for s in steps] == [(0.2, 0.4), (0.4, 0.55)]
    assert all(0.0 <= s["sign_test_p"] <= 1.0 and s["gained"] >= 0 and s["lost"] >= 0 for s in steps)
    assert main(["table", str(path)]) == 0
    assert "0.2→0.4 +" in capsys.readouterr().out
    assert main(["table", str(tmp_path / "absent.npz")]) == 2
    assert "does not exist" in capsys.readouterr().err


SHIPPED = shipped_table_path()
needs_shipped = pytest.mark.skipif(not SHIPPED.is_file(), reason="shipped table not built yet")


@needs_shipped
def test_shipped_table_is_the_default_and_matches_the_scenario_ratios() -> None:
    ratios = OffloadConfig().nonzero_ratios
    t = resolve_table("shipped", ratios=ratios)
    assert t.ratios == ratios
    prov = t.provenance
    assert prov["dataset"] == "fashion-mnist" and prov["table_version"] == TABLE_VERSION
    assert prov["feature_dim"] == int(np.prod(prov["feature_shape"]))
    assert len(prov["model_hash"]) == 64 and prov["train_seconds"] > 0
    assert {k: t.split(k).size for k in t.splits} == {"drl_train": 5000, "val": 1000, "test": 1000}
    assert SHIPPED.stat().st_size < 5_000_000


@needs_shipped
def test_shipped_table_quality_on_test_split() -> None:
    t = LogitTable.load(SHIPPED)
    m = table_metrics(t)["test"]
    uav = list(m["uav_accuracy"].values())
    assert uav[-1] - m["local_accuracy"] >= 0.05, m  # offloading at ω = 0.55 is worth ≥ 5 points
    assert min(uav) > m["local_accuracy"], m
    assert m["local_entropy_auroc"] >= 0.8, m  # local entropy flags local errors
    assert uav[1] > uav[0], m  # 0.2 -> 0.4 does rise
    # provenance's recorded accuracies are those of the stored values
    assert t.provenance["metrics"]["test"]["local_accuracy"] == pytest.approx(m["local_accuracy"])


@needs_shipped
@pytest.mark.xfail(
    strict=True,
    reason="known gap (docs/inference.md): on Fashion-MNIST UAV parts dedicated to one ratio reach "
    "the same accuracy at ω = 0.2 / 0.4 / 0.55 (`marl-uav probe-ratios`), so the test split's "
    "89.4 / 89.9 / 89.0 % is noise around a flat ceiling",
)
def test_shipped_table_uav_accuracy_rises_with_every_ratio() -> None:
    m = table_metrics(LogitTable.load(SHIPPED))["test"]
    uav = list(m["uav_accuracy"].values())
    assert all(b > a for a, b in zip(uav, uav[1:])), uav


LOW = shipped_table_path("shipped_low_ratio")
needs_low = pytest.mark.skipif(not LOW.is_file(), reason="low-ratio table not built yet")


@needs_low
def test_low_ratio_table_is_the_prepare_config_build() -> None:
    from marl_uav.inference.config import CONFIG_DIR, load_prepare_config

    cfg = load_prepare_config(CONFIG_DIR / "fashion_mnist_low_ratio.yaml")
    t = resolve_table("shipped_low_ratio", ratios=cfg.nonzero_ratios)
    assert t.provenance["prepare_config"]["ratios"] == list(cfg.ratios)
    assert {k: t.split(k).size for k in t.splits} == {"drl_train": 5000, "val": 5000, "test": 5000}
    with np.load(LOW) as stored:  # kept small: probabilities stored as float16
        assert all(stored[f"{k}/{a}"].dtype == np.float16 for k in t.splits for a in ("p_local", "p_uav"))
    assert LOW.stat().st_size < 2_000_000


@needs_low
@pytest.mark.parametrize("split", ["drl_train", "val", "test"])
def test_low_ratio_table_rises_significantly_at_every_step(split: str) -> None:
    m = table_metrics(LogitTable.load(LOW))[split]
    for step in m["uav_ratio_steps"]:
        assert step["gained"] > step["lost"] and step["sign_test_p"] < 0.05, (split, step)


def test_unknown_shipped_table_name_is_an_error() -> None:
    with pytest.raises(TableError, match="shipped tables"):
        shipped_table_path("shipped_tiny")
