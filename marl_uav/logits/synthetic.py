"""A clearly *synthetic* logit table, for tests and quick experiments only.

Not a model of any dataset: each sample gets a hidden difficulty u ~ U(0, 1); the local
classifier's margin for the true class falls with u (so local errors concentrate on
high-entropy samples), and the UAV-side margin adds a gain that rises with ω on top of the same
noise (so UAV accuracy rises with ω, sample by sample). The real table comes from
`marl-uav prepare`.
"""

from __future__ import annotations

import numpy as np

from marl_uav.logits.table import SPLITS, TABLE_VERSION, LogitSplit, LogitTable


def _softmax(x: np.ndarray) -> np.ndarray:
    z = x - x.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=-1, keepdims=True)


def synthetic_table_bytes(samples: int, num_ratios: int, num_classes: int = 10) -> int:
    """`synthetic_table`'s peak memory: per split float64 logits of the local and every UAV
    ratio's model with their softmax temporaries (about five copies), and every split's float32
    result kept."""
    per_split = samples * num_classes * (num_ratios + 1)
    return int(per_split * 8 * 5 + len(SPLITS) * per_split * 4)


def synthetic_table(
    *,
    ratios: tuple[float, ...] = (0.2, 0.4, 0.55),
    samples_per_split: int = 2000,
    num_classes: int = 10,
    seed: int = 0,
) -> LogitTable:
    """Build a synthetic table with `samples_per_split` samples in each of SPLITS."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5EED]))
    r = np.asarray(ratios, dtype=np.float64)
    splits = {}
    for name in SPLITS:
        S = samples_per_split
        labels = rng.integers(0, num_classes, size=S)
        u = rng.uniform(0.0, 1.0, size=S)
        noise = rng.normal(0.0, 1.0, size=(S, num_classes))
        local = noise.copy()
        local[np.arange(S), labels] += 6.0 * (1.0 - u) ** 0.6
        # UAV: same noise, larger true-class margin growing with ω (monotone per sample).
        gain = 2.0 * (r / r.max()) ** 0.7
        uav = np.repeat(noise[:, None, :], len(r), axis=1)
        uav[np.arange(S), :, labels] += (6.0 * (1.0 - u) ** 0.6)[:, None] + gain[None, :] * (0.5 + u)[:, None]
        splits[name] = LogitSplit(
            labels_S=labels.astype(np.int64),
            p_local_SC=_softmax(local).astype(np.float32),
            p_uav_SRC=_softmax(uav).astype(np.float32),
        )
    table = LogitTable(
        ratios=tuple(float(x) for x in ratios),
        splits=splits,
        provenance={"dataset": "synthetic", "seed": seed, "table_version": TABLE_VERSION},
        source="<synthetic>",
    )
    table.validate()
    return table
