"""UAV mobility with the return rule (paper §II-A, §IV-B).

q[n+1] = q[n] + vΔt (cos θ, sin θ), unless the position that heading would reach leaves too few
slots to get home: if N − n − 1 ≤ T_min[n+1] = ⌈‖q[n+1] − q_end‖ / (vΔt)⌉ (1-based n), the UAV
flies straight to the destination instead. **(ours)** the final approach may stop exactly on the
destination (it moves min(vΔt, distance)), so q[N] = q_end for every heading sequence.
"""

from __future__ import annotations

import numpy as np

from marl_uav.sim.geometry import sq_norm2

_SNAP = 1e-9  # relative slack: a remaining distance within vΔt(1+1e-9) lands exactly on q_end


def step_positions(
    q_B2: np.ndarray,
    theta_B: np.ndarray,
    slot: int,
    *,
    num_slots: int,
    step_m: float,
    end_2: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Move from slot `slot` (0-based) to `slot + 1`. Returns (q_next_B2, returned_B), where
    `returned_B` marks episodes the return rule overrode."""
    # (cos, sin) written into one buffer: the same values np.stack would give, fewer calls.
    cos = np.cos(theta_B)
    unit = np.empty((*cos.shape, 2), dtype=cos.dtype)
    unit[..., 0] = cos
    unit[..., 1] = np.sin(theta_B)
    cand = q_B2 + step_m * unit
    remaining = num_slots - 2 - slot  # moves left after this one (= N − n − 1, 1-based n)
    to_end_c = end_2 - cand
    t_min = np.ceil(np.sqrt(sq_norm2(to_end_c)) / step_m)
    straight = remaining <= t_min
    if not straight.any():
        return cand, straight
    to_end = end_2 - q_B2
    dist = np.sqrt(sq_norm2(to_end))
    arrive = dist <= step_m * (1.0 + _SNAP)
    scale = np.divide(step_m, dist, out=np.zeros_like(dist), where=dist > 0)
    moved = q_B2 + to_end * scale[:, None]
    straight_q = np.where(arrive[:, None], end_2[None, :], moved)
    return np.where(straight[:, None], straight_q, cand), straight
