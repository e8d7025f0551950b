"""The relaxations the learner differentiates through: the Gumbel-softmax of a ratio choice, the
relaxed top-U of a selection (ours), and the hard top-U mask. The collector's numpy spellings
are `agents.learned` (`relaxed_top_k_np`), pinned to these by a test."""

from __future__ import annotations

import torch


def gumbel_softmax(logits: torch.Tensor, tau: float, gumbel: torch.Tensor) -> torch.Tensor:
    """softmax((z + g) / τ) over the last axis, g ~ Gumbel(0, 1) given (reparameterised)."""
    return torch.softmax((logits + gumbel) / tau, dim=-1)


def relaxed_top_k(scores: torch.Tensor, k: int, tau: float) -> torch.Tensor:
    """Relaxed k-hot vector of the top-k of `scores` over the last axis (successive softmax,
    Xie & Ermon 2019, "Reparameterizable subset sampling via continuous relaxations"): k
    softmaxes at temperature τ, each after down-weighting what the previous ones picked by
    log(1 − α). Sums to k; as τ → 0 it tends to the k-hot vector of top-k(scores). With
    scores = z + g (Gumbel) its hard sample is the Gumbel-top-k. `agents.learned.relaxed_top_k_np`
    is the numpy spelling (the collector's), pinned to this one by a test."""
    s = scores
    alpha = torch.zeros_like(scores)
    out = torch.zeros_like(scores)
    tiny = torch.finfo(scores.dtype).tiny
    for _ in range(k):
        s = s + torch.log(torch.clamp(1.0 - alpha, min=tiny))
        alpha = torch.softmax(s / tau, dim=-1)
        out = out + alpha
    return out


def hard_top_k(scores: torch.Tensor, k: int) -> torch.Tensor:
    """{0, 1} mask of the k largest entries of the last axis (ties to the lower index, as
    `marl_uav.sim.offload.top_u`)."""
    order = torch.argsort(scores, dim=-1, descending=True, stable=True)[..., :k]  # stable: ties keep index order
    return torch.zeros_like(scores).scatter_(-1, order, 1.0)
