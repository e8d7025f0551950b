"""Feature compression ψ(z, ω) and zero interpolation φ (paper §II-C).

ψ keeps the ⌈ω·d⌉ largest-magnitude entries of each sample's d-dimensional feature (magnitude
pruning) and φ puts them back in place with zeros elsewhere; since the UAV part only ever sees
φ(ψ(z, ω), ω), `compress` returns that dense, zero-filled tensor directly. Ties are broken by
`torch.topk` (exactly ⌈ω·d⌉ entries survive even when magnitudes tie, e.g. ReLU zeros).
"""

from __future__ import annotations

import math

import torch


def kept_entries(omega: float, d: int) -> int:
    """⌈ω·d⌉, robust to float error: 0.55·100 is 55.000000000000007 in binary (55, not 56) and a
    float32 ratio 0.2 is 0.20000000298 (rounded back to 7 decimals first)."""
    if not (0.0 <= omega <= 1.0):
        raise ValueError(f"compression ratio must lie in [0, 1], got {omega}")
    return min(d, math.ceil(round(round(omega, 7) * d, 6)))


def compress(z: torch.Tensor, omega: float | torch.Tensor) -> torch.Tensor:
    """φ(ψ(z, ω), ω): zero all but the ⌈ω·d⌉ largest-|z| entries of each sample.

    `z` is (N, ...) with d = prod(...) entries per sample; `omega` is one ratio or an (N,)
    tensor of per-sample ratios. Returns a tensor of z's shape.
    """
    n = z.shape[0]
    flat = z.reshape(n, -1)
    d = flat.shape[1]
    if isinstance(omega, torch.Tensor) and omega.ndim == 1:
        if omega.shape[0] != n:
            raise ValueError(f"need one ratio per sample: {omega.shape[0]} ratios for {n} samples")
        ks = torch.tensor([kept_entries(float(w), d) for w in omega.tolist()], device=z.device)
        if ks.numel() == 0:
            return z.clone()
        kmax = int(ks.max())
        if kmax == 0:
            return torch.zeros_like(z)
        idx = flat.abs().topk(kmax, dim=1).indices  # sorted by magnitude, largest first
        keep_cols = torch.arange(kmax, device=z.device)[None, :] < ks[:, None]
        mask = torch.zeros_like(flat, dtype=torch.bool)
        mask.scatter_(1, idx, keep_cols)
    else:
        k = kept_entries(float(omega), d)
        if k >= d:
            return z.clone()
        if k == 0:
            return torch.zeros_like(z)
        idx = flat.abs().topk(k, dim=1).indices
        mask = torch.zeros_like(flat, dtype=torch.bool)
        mask.scatter_(1, idx, True)
    return torch.where(mask, flat, torch.zeros_like(flat)).reshape(z.shape)
