"""Building the logit table from a trained split model, and the table's quality metrics.

`build_table` runs the model once per sample: z = f_k(x), p^d = softmax(g^d(z)) and, for every
ω ∈ Ω∖{0}, p^s(ω) = softmax(g^s(φ(ψ(z, ω), ω))). The metrics (`table_metrics`, `auroc`) are
numpy-only; torch is imported only by the functions that run the model, so `marl-uav table`
stays cheap.
"""

from __future__ import annotations

from datetime import datetime, timezone
from fractions import Fraction
from math import comb
from typing import TYPE_CHECKING, Any

import numpy as np

from marl_uav.inference.datasets import ImageDataset
from marl_uav.logits.table import TABLE_VERSION, LogitSplit, LogitTable

if TYPE_CHECKING:
    import torch

    from marl_uav.inference.model import SplitResNet


def auroc(scores: np.ndarray, positives: np.ndarray) -> float:
    """Area under the ROC curve of `scores` for detecting `positives` (ties count one half);
    NaN if either class is empty."""
    s = np.asarray(scores, dtype=np.float64)
    pos = np.asarray(positives, dtype=bool)
    n_pos, n_neg = int(pos.sum()), int((~pos).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    order = np.argsort(s, kind="mergesort")
    ranks = np.empty(len(s), dtype=np.float64)
    sorted_s = s[order]
    # average ranks over ties
    _, first, counts = np.unique(sorted_s, return_index=True, return_counts=True)
    avg = first + (counts - 1) / 2.0 + 1.0
    ranks[order] = np.repeat(avg, counts)
    return float((ranks[pos].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


def sign_test_p(gained: int, lost: int) -> float:
    """Exact two-sided sign test (McNemar's exact test) on the discordant pairs of two
    classifiers scored on the same samples: P(a split at least this uneven | no difference)."""
    if gained < 0 or lost < 0:
        raise ValueError(f"counts must be >= 0, got gained={gained}, lost={lost}")
    n = gained + lost
    if n == 0:
        return 1.0
    tail = sum(comb(n, i) for i in range(min(gained, lost) + 1))
    return min(1.0, float(Fraction(2 * tail, 2**n)))


def paired_change(correct_a: np.ndarray, correct_b: np.ndarray) -> dict[str, Any]:
    """How going from classifier a to b changes per-sample correctness: samples gained (b right,
    a wrong), lost (a right, b wrong) and the sign test's p-value for "no difference"."""
    a = np.asarray(correct_a, dtype=bool)
    b = np.asarray(correct_b, dtype=bool)
    if a.shape != b.shape:
        raise ValueError(f"need per-sample results of the same samples: shapes {a.shape} and {b.shape}")
    gained, lost = int((~a & b).sum()), int((a & ~b).sum())
    return {"gained": gained, "lost": lost, "sign_test_p": sign_test_p(gained, lost)}


def format_step(step: dict[str, Any]) -> str:
    """One `paired_change` between two ratios as text: `0.2→0.4 +28/−23 (p=0.58)`."""
    return f"{step['from']:g}→{step['to']:g} +{step['gained']}/−{step['lost']} (p={step['sign_test_p']:.2g})"


def table_metrics(table: LogitTable) -> dict[str, Any]:
    """Per split: samples, local accuracy, UAV accuracy per ω, UAV gain at the largest ω over
    local, whether UAV accuracy rises with ω, the paired change between consecutive ratios
    (`uav_ratio_steps`: samples gained / lost and the sign test's p-value, which says whether a
    rise or fall is more than the split's sampling noise) and the AUROC of local entropy for
    local errors."""
    out: dict[str, Any] = {}
    for name, s in table.splits.items():
        uav = s.uav_accuracy()
        local = s.local_accuracy()
        errors = s.p_local_SC.argmax(1) != s.labels_S
        correct = s.p_uav_SRC.argmax(2) == s.labels_S[:, None]  # (S, R)
        steps = [
            {"from": a, "to": b, **paired_change(correct[:, j], correct[:, j + 1])}
            for j, (a, b) in enumerate(zip(table.ratios, table.ratios[1:]))
        ]
        out[name] = {
            "samples": s.size,
            "local_accuracy": local,
            "uav_accuracy": {f"{r:g}": a for r, a in zip(table.ratios, uav)},
            "uav_gain_at_max_ratio": (uav[-1] - local) if uav else float("nan"),
            "uav_rises_with_ratio": bool(all(b > a for a, b in zip(uav, uav[1:]))),
            "uav_ratio_steps": steps,
            "local_entropy_auroc": auroc(s.local_entropy(), errors),
        }
    return out


def _probs(logits: torch.Tensor) -> np.ndarray:
    import torch

    p: np.ndarray = torch.softmax(logits.double(), dim=1).float().cpu().numpy()
    return p


def infer_split(
    model: SplitResNet,
    images: np.ndarray,
    ratios: tuple[float, ...],
    device: torch.device | str,
    batch: int = 500,
) -> tuple[np.ndarray, np.ndarray]:
    """Live inference: p^d (S, C) and p^s (S, R, C) for uint8 images (S, C, H, W)."""
    import torch

    from marl_uav.inference.compression import compress

    model.eval()
    p_local, p_uav = [], []
    with torch.no_grad():
        for i in range(0, len(images), batch):
            x = torch.from_numpy(images[i : i + batch]).to(device)
            z = model.features(x)
            p_local.append(_probs(model.local_logits(z)))
            p_uav.append(np.stack([_probs(model.uav_logits(compress(z, r))) for r in ratios], axis=1))
    c = model.spec.num_classes
    if not p_local:
        return np.zeros((0, c), np.float32), np.zeros((0, len(ratios), c), np.float32)
    return np.concatenate(p_local), np.concatenate(p_uav)


def build_table(
    model: SplitResNet,
    splits: dict[str, ImageDataset],
    ratios: tuple[float, ...],
    *,
    device: torch.device | str = "cpu",
    provenance: dict[str, Any] | None = None,
) -> LogitTable:
    """The logit table of `model` over `splits` (names from SPLITS) at ratios Ω∖{0}."""
    out = {}
    for name, part in splits.items():
        p_local, p_uav = infer_split(model, part.images, ratios, device)
        out[name] = LogitSplit(labels_S=part.labels.astype(np.int64), p_local_SC=p_local, p_uav_SRC=p_uav)
    prov: dict[str, Any] = {
        "table_version": TABLE_VERSION,
        "feature_dim": model.feature_dim,
        "created_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        **(provenance or {}),
    }
    table = LogitTable(ratios=tuple(float(r) for r in ratios), splits=out, provenance=prov)
    # Metrics of the stored (float16-rounded) values, so provenance matches what users load.
    rounded = LogitTable(
        ratios=table.ratios,
        splits={
            k: LogitSplit(
                s.labels_S,
                s.p_local_SC.astype(np.float16).astype(np.float32),
                s.p_uav_SRC.astype(np.float16).astype(np.float32),
            )
            for k, s in out.items()
        },
    )
    prov["metrics"] = table_metrics(rounded)
    prov["accuracy"] = rounded.accuracy_summary()
    table.validate()
    return table
