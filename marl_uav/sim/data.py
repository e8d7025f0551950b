"""Data streams and precomputed outcomes: which sample each GD sees, and what each answer costs.

Each GD draws one sample per period from its own pool over one split of the logit table. IID:
the split shuffled (scenario seed) and evenly partitioned. Non-IID (§V-D): sorted by local
entropy, descending, cut into K contiguous parts, GD 1 hardest. Outcomes are precomputed per
sample for every option (0 = local answer, i = UAV answer at ratio index i), so a period's end
is two array lookups.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marl_uav.inference.table import LogitSplit
from marl_uav.sim.rng import stream


@dataclass(frozen=True)
class Outcomes:
    """Per-sample costs of every answer option. S samples, O = 1 + |Ω∖{0}| options, C classes."""

    ce_SO: np.ndarray
    """Cross-entropy −log p_y of each option."""
    correct_SO: np.ndarray
    """argmax p == y for each option."""
    entropy_S: np.ndarray
    """Local entropy t (nats)."""
    num_classes: int

    @classmethod
    def from_split(cls, split: LogitSplit, ce_floor: float) -> Outcomes:
        p = np.concatenate([split.p_local_SC[:, None, :], split.p_uav_SRC], axis=1).astype(np.float64)
        y = split.labels_S
        p_true = p[np.arange(len(y)), :, y]
        return cls(
            ce_SO=-np.log(np.maximum(p_true, ce_floor)),
            correct_SO=p.argmax(axis=2) == y[:, None],
            entropy_S=split.local_entropy(),
            num_classes=int(split.p_local_SC.shape[1]),
        )


def gd_pools(entropy_S: np.ndarray, num_gds: int, mode: str, seed: int) -> list[np.ndarray]:
    """Sample indices each GD draws from."""
    s = len(entropy_S)
    if s < num_gds:
        raise ValueError(f"the table split has {s} samples, fewer than the {num_gds} GDs")
    if mode == "iid":
        order = stream(seed, "partition").permutation(s)
    elif mode == "non_iid":
        order = np.argsort(-entropy_S, kind="stable")
    else:
        raise ValueError(f"data.stream must be iid or non_iid, got {mode!r}")
    return [np.asarray(part) for part in np.array_split(order, num_gds)]


def draw_samples(pools: list[np.ndarray], num_periods: int, episode_seed: int) -> np.ndarray:
    """(P, K) sample indices for one episode: each GD draws uniformly (with replacement) from its
    pool, from the episode's `data` stream."""
    out = np.empty((num_periods, len(pools)), dtype=np.result_type(*pools))
    fill_samples(pools, num_periods, episode_seed, out)
    return out


def fill_samples(pools: list[np.ndarray], num_periods: int, episode_seed: int, out_PK: np.ndarray) -> None:
    """`draw_samples` written into `out_PK` (reset fills the whole (B, P, K) block this way
    instead of stacking B·K small arrays): the same generator calls in the same order."""
    rng = stream(episode_seed, "data")
    for k, pool in enumerate(pools):
        out_PK[:, k] = pool[rng.integers(0, len(pool), size=num_periods)]

