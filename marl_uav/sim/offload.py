"""Offloading: top-U selection, upload success over the window, inference outcome, capacity.

GD k's upload succeeds iff Σ_{slots in window} r_k·Δt ≥ b_k = ω_k·D_k (paper §II-C); then its
answer is p^s_k(ω_k), else the local p^d_k.
"""

from __future__ import annotations

import numpy as np


def top_u(scores_BK: np.ndarray, u: int) -> np.ndarray:
    """(B, K) bool: the U largest scores per row; ties go to the lower GD index."""
    scores_BK = np.asarray(scores_BK, dtype=np.float64)
    order = np.argsort(-scores_BK, axis=1, kind="stable")[:, :u]
    sel = np.zeros(scores_BK.shape, dtype=bool)
    sel[np.arange(len(sel))[:, None], order] = True  # = put_along_axis, without its Python layers
    return sel


def upload_bits(ratio_BK: np.ndarray, payload_bits: float) -> np.ndarray:
    """b = ω·D (bits)."""
    return ratio_BK * payload_bits


def upload_succeeds(delivered_bits_BK: np.ndarray, needed_bits_BK: np.ndarray) -> np.ndarray:
    """Success iff the window's capacity covers the payload (equality succeeds)."""
    return delivered_bits_BK >= needed_bits_BK


def outcome_option(
    selected_BK: np.ndarray, ratio_idx_BK: np.ndarray, delivered_bits_BK: np.ndarray, needed_bits_BK: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Returns (option_BK, offloaded_BK, upload_ok_BK): option 0 = local answer, option i ≥ 1 =
    UAV answer at ratio index i; offloaded = selected with ω > 0 (an attempt)."""
    offloaded = selected_BK & (ratio_idx_BK > 0)
    ok = offloaded & upload_succeeds(delivered_bits_BK, needed_bits_BK)
    return np.where(ok, ratio_idx_BK, 0), offloaded, ok


def window_capacity(rate_BTK: np.ndarray, window_mask_T: np.ndarray, slot_s: float) -> np.ndarray:
    """(B, K) bits deliverable over the window slots of a rate trace (B, T, K)."""
    return np.sum(rate_BTK[:, window_mask_T, :], axis=1) * slot_s


def max_feasible_ratio_index(capacity_bits: np.ndarray, ratios_W: np.ndarray, payload_bits: float) -> np.ndarray:
    """Index into Ω of the largest ratio whose payload fits `capacity_bits` (0 if none > 0 fits)."""
    need_W = np.asarray(ratios_W) * payload_bits
    fits = need_W[None, ...] <= np.asarray(capacity_bits)[..., None]
    # ratios are increasing: the last True is the largest feasible ratio; index 0 always fits.
    return (fits.shape[-1] - 1 - np.argmax(fits[..., ::-1], axis=-1)).astype(np.int64)
