"""Uplink channel (paper §II-D): free-space path loss on orthogonal channels.

d_k = sqrt(‖q − l_k‖² + H²), γ_k = λ p / (σ² d_k²), r_k = B log2(1 + γ_k).
"""

from __future__ import annotations

import math

import numpy as np

from marl_uav.config import ChannelConfig


def slant_distance(q_B2: np.ndarray, gd_K2: np.ndarray, altitude_m: float) -> np.ndarray:
    """(B, K) UAV–GD distances (m)."""
    d = q_B2[:, None, :] - gd_K2[None, :, :]
    return np.sqrt(np.sum(d * d, axis=-1) + altitude_m**2)


def rate_from_distance(dist: np.ndarray, channel: ChannelConfig) -> np.ndarray:
    """Achievable rate (bit/s) at slant distance `dist` (m)."""
    snr = channel.snr_at_1m / (dist * dist)
    return channel.bandwidth_hz * np.log2(1.0 + snr)


def rates(q_B2: np.ndarray, gd_K2: np.ndarray, altitude_m: float, channel: ChannelConfig) -> np.ndarray:
    """(B, K) uplink rates (bit/s) with the UAV at q."""
    return rate_from_distance(slant_distance(q_B2, gd_K2, altitude_m), channel)


def rates_fast(
    q_B2: np.ndarray, gd_K2: np.ndarray, altitude_sq: float, snr_at_1m: float, bandwidth_hz: float
) -> np.ndarray:
    """`rates` with the constants resolved (the per-slot hot path): the same operations in the
    same order, so the same bits, without the config property lookups."""
    if q_B2.shape[0] == 1 and len(gd_K2) <= 8 and q_B2.dtype == np.float64:
        # B = 1: the geometry on Python floats (exactly rounded, the same bits as the array ops
        # below) beats a dozen numpy calls on K-element arrays; log2 stays numpy's.
        qx, qy = q_B2[0].tolist()
        x = []
        for gx, gy in gd_K2.tolist():
            dx = qx - gx
            dy = qy - gy
            dist = math.sqrt((dx * dx + dy * dy) + altitude_sq)
            x.append(1.0 + snr_at_1m / (dist * dist))
        return (bandwidth_hz * np.log2(np.array(x)))[None, :]
    dx = q_B2[:, None, 0] - gd_K2[None, :, 0]
    dy = q_B2[:, None, 1] - gd_K2[None, :, 1]
    # dx² + dy²: the bits np.sum(d * d, -1) gives, without a reduction over a length-2 axis
    dist = np.sqrt((dx * dx + dy * dy) + altitude_sq)
    return bandwidth_hz * np.log2(1.0 + snr_at_1m / (dist * dist))
