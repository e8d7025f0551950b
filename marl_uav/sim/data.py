"""Data streams and precomputed outcomes: which sample each GD sees, and what each answer costs.

Each GD draws one sample per period from its own pool over one split of the logit table. IID:
the split shuffled (scenario seed) and evenly partitioned. Non-IID (§V-D): sorted by local
entropy, descending, cut into K contiguous parts, GD 0 hardest. Outcomes are precomputed per
sample for every option (0 = local answer, i = UAV answer at ratio index i), so a period's end
is two array lookups.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from marl_uav.logits.table import LogitSplit, TableError
from marl_uav.sim.rng import raw_draws, stream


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

    def loss_SO(self, inference: str, fit: Outcomes | None = None) -> np.ndarray:
        """The loss a period charges each option (`reward.inference`): `ce_SO` (cross_entropy),
        1 − `correct_SO` as float64 (errors), or 1 − the mean correctness of the option over
        `fit`'s samples in the same local-entropy bin (expected_errors; `expected_correct`)."""
        if inference == "cross_entropy":
            return self.ce_SO
        if inference == "errors":
            return 1.0 - self.correct_SO.astype(np.float64)
        if inference == "expected_errors":
            if fit is None:
                raise ValueError("reward.inference: expected_errors needs the outcomes it is fitted on")
            return 1.0 - expected_correct(fit, self.entropy_S)
        raise ValueError(f"reward.inference: expected cross_entropy, errors or expected_errors, got {inference!r}")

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


EXPECTED_LOSS_BINS = 20
"""Local-entropy bins of `expected_correct` (quantiles of the fitting split)."""


def entropy_bins(entropy_S: np.ndarray, bins: int) -> np.ndarray:
    """Inner edges (nats, increasing) of `bins` entropy-quantile bins of `entropy_S`, ties merged:
    bin i holds entropies in [edges[i-1], edges[i]) (`np.searchsorted(edges, t, side="right")`)."""
    return np.unique(np.quantile(entropy_S, np.linspace(0.0, 1.0, bins + 1)[1:-1]))


def expected_correct(fit: Outcomes, entropy_S: np.ndarray, bins: int = EXPECTED_LOSS_BINS) -> np.ndarray:
    """(S, O) float64: for samples of local entropy `entropy_S`, each answer option's mean
    correctness over `fit`'s samples in the same entropy bin (`entropy_bins` of `fit`) — the
    probability that the option answers right given what a policy observes of the sample (its
    entropy). A bin without fitting samples gets 0 (quantile bins are never empty)."""
    edges = entropy_bins(fit.entropy_S, bins)
    b_fit = np.searchsorted(edges, fit.entropy_S, side="right")
    nb = len(edges) + 1
    sums = np.zeros((nb, fit.correct_SO.shape[1]))
    np.add.at(sums, b_fit, fit.correct_SO.astype(np.float64))
    mean_BO = sums / np.maximum(np.bincount(b_fit, minlength=nb), 1)[:, None]
    return mean_BO[np.searchsorted(edges, entropy_S, side="right")]


def gd_pools(
    entropy_S: np.ndarray, num_gds: int, mode: str, seed: int, where: str = "the logit table split"
) -> list[np.ndarray]:
    """Sample indices each GD draws from."""
    s = len(entropy_S)
    if s < num_gds:
        raise TableError(
            f"{where} has {s} samples, fewer than the {num_gds} GDs (gds.count); each GD needs a pool of at "
            "least one sample: use a larger table or fewer GDs"
        )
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


_MASK32 = np.uint64(0xFFFFFFFF)
_REPLAY_OK: dict[tuple[tuple[int, ...], int], bool] = {}


def fill_samples_batch(pools: list[np.ndarray], num_periods: int, seeds: Sequence[int], out_BPK: np.ndarray) -> None:
    """`fill_samples` for B episodes at once, the same numbers.

    `Generator.integers(0, n, size)` (n ≤ 2³²) is Lemire's method on the bit generator's
    32-bit outputs — for PCG64 the low then the high half of each 64-bit draw, continuing across
    calls: value = (u32·n) >> 32, redrawn while (u32·n) mod 2³² < (2³² − n) mod n. Its per-call
    overhead (~4 µs) dominated `reset` at large B, so this replays the method on each episode's
    raw draws (`rng.raw_draws`, vectorised too), vectorised over episodes and GDs. Episodes where
    a redraw would occur (probability < K·P·n / 2³², ~1e-5 here), pools this replay cannot serve
    (a pool of one sample), and any numpy whose `integers` does not match the replay (checked once
    per pool layout) take `fill_samples`."""
    if len(seeds) < 8:  # a handful of episodes: the plain per-episode draws are as fast
        for i, s in enumerate(seeds):
            fill_samples(pools, num_periods, s, out_BPK[i])
        return
    sizes = tuple(len(p) for p in pools)
    key = (sizes, num_periods)
    if key not in _REPLAY_OK:
        _REPLAY_OK[key] = min(sizes) > 1 and max(sizes) < 2**32 and _replay_matches(pools, num_periods)
    if not _REPLAY_OK[key]:
        for i, s in enumerate(seeds):
            fill_samples(pools, num_periods, s, out_BPK[i])
        return
    redo = _replay(pools, num_periods, seeds, out_BPK)
    for j in np.flatnonzero(redo).tolist():
        fill_samples(pools, num_periods, seeds[j], out_BPK[j])


def _replay(pools: list[np.ndarray], num_periods: int, seeds: Sequence[int], out_BPK: np.ndarray) -> np.ndarray:
    """Fill out_BPK by replaying `integers`; returns the episodes that need a redraw (not filled)."""
    b, k, p = len(seeds), len(pools), num_periods
    need = k * p
    m64 = (need + 1) // 2
    raw = raw_draws([int(s) for s in seeds], "data", m64)
    u32 = np.empty((b, 2 * m64), dtype=np.uint64)
    u32[:, 0::2] = raw & _MASK32
    u32[:, 1::2] = raw >> np.uint64(32)
    n = np.array([len(pool) for pool in pools], dtype=np.uint64)[None, :, None]
    m = u32[:, :need].reshape(b, k, p) * n
    threshold = (np.uint64(2**32) - n) % n
    redo: np.ndarray = np.asarray(((m & _MASK32) < threshold).any(axis=(1, 2)))
    idx = (m >> np.uint64(32)).astype(np.int64)
    for j, pool in enumerate(pools):
        out_BPK[:, :, j] = pool[idx[:, j, :]]
    return redo


def _replay_matches(pools: list[np.ndarray], num_periods: int) -> bool:
    seeds = list(range(16))
    dtype = np.result_type(*pools)
    fast = np.empty((len(seeds), num_periods, len(pools)), dtype=dtype)
    redo = _replay(pools, num_periods, seeds, fast)
    ref = np.stack([draw_samples(pools, num_periods, s) for s in seeds])
    keep = ~redo
    return bool(np.array_equal(fast[keep], ref[keep]))
