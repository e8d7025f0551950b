"""UAV mobility with the return rule (paper §II-A, §IV-B).

q[n+1] = q[n] + vΔt (cos θ, sin θ), unless the position that heading would reach leaves too few
slots to get home: if N − n − 1 ≤ T_min[n+1] = ⌈‖q[n+1] − q_end‖ / (vΔt)⌉ (1-based n), the UAV
flies straight to the destination instead. **(ours)** the final approach may stop exactly on the
destination (it moves min(vΔt, distance)), so q[N] = q_end for every heading sequence.
"""

from __future__ import annotations

import math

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
    if cos.shape == (1,) and cos.dtype == np.float64 and q_B2.dtype == np.float64:
        return _step_one(q_B2, float(cos[0]), float(np.sin(theta_B)[0]), slot, num_slots, step_m, end_2)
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


def _step_one(
    q_12: np.ndarray, cos: float, sin: float, slot: int, num_slots: int, step_m: float, end_2: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """`step_positions` for B = 1 on Python floats: the same IEEE operations (products, sums,
    quotients, sqrt and ceil are exactly rounded in both), so the same bits, in a fraction of the
    time that a dozen numpy calls on 2-element arrays take. cos/sin still come from numpy."""
    qx, qy = q_12[0].tolist()
    ex, ey = end_2.tolist()
    cx = qx + step_m * cos
    cy = qy + step_m * sin
    tx = ex - cx
    ty = ey - cy
    remaining = num_slots - 2 - slot
    if not remaining <= math.ceil(math.sqrt(tx * tx + ty * ty) / step_m):
        return np.array([[cx, cy]]), np.zeros(1, dtype=bool)
    dx = ex - qx
    dy = ey - qy
    dist = math.sqrt(dx * dx + dy * dy)
    if dist <= step_m * (1.0 + _SNAP):
        return np.array([[ex, ey]]), np.ones(1, dtype=bool)
    scale = step_m / dist
    return np.array([[qx + dx * scale, qy + dy * scale]]), np.ones(1, dtype=bool)
