"""Upload capacity along a known trajectory, and the per-ratio feasibility it implies.

Used by `marl-uav scenario` (feasibility along the reference path, the payload calibration of
DESIGN §2), by the channel-aware bounds, and by tests. Capacities are accumulated slot by slot
in the same order as `core.advance`, so they equal what the simulator delivers bit for bit.
With shadowing on, pass the episodes' draws (`BatchState.shadow_db_BNK`, or
`episode_shadowing` for given seeds): slot n of a trajectory sees slot n's shadowing.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from marl_uav.sim.channel import draw_shadowing, rates
from marl_uav.sim.world import World


def episode_shadowing(world: World, seeds: Sequence[int]) -> np.ndarray | None:
    """(B, N, K) shadowing (dB) the episodes of `seeds` see (what `reset` draws); None if off."""
    return draw_shadowing(seeds, world.num_slots, world.num_gds, world.cfg.channel.shadowing_db)


def trajectory_rates(world: World, traj_BN2: np.ndarray, shadow_db_BNK: np.ndarray | None = None) -> np.ndarray:
    """(B, N, K) rates (bit/s) with the UAV at each trajectory point."""
    traj = np.asarray(traj_BN2, dtype=np.float64)
    b, n, _ = traj.shape
    cfg = world.cfg
    if cfg.channel.shadowing_db > 0.0 and shadow_db_BNK is None:
        raise ValueError("trajectory_rates: the scenario has shadowing; pass the episodes' shadow_db_BNK")
    shadow = None if shadow_db_BNK is None else np.broadcast_to(shadow_db_BNK, (b, n, world.num_gds)).reshape(b * n, -1)
    r = rates(traj.reshape(b * n, 2), world.gd_xy_K2, cfg.flight.altitude_m, cfg.channel, shadow)
    return r.reshape(b, n, world.num_gds)


def capacity_from_rates(world: World, r_BNK: np.ndarray) -> np.ndarray:
    """(B, P, K) bits each GD's window carries under the per-slot rates (B, N, K)."""
    sch = world.schedule
    out = np.zeros((r_BNK.shape[0], sch.num_periods, world.num_gds))
    for p in range(sch.num_periods):
        out[:, p] = _accumulate(world, r_BNK[:, list(sch.window_slots(p))])
    return out


def window_capacity(world: World, traj_BW2: np.ndarray, shadow_db_BWK: np.ndarray | None = None) -> np.ndarray:
    """(B, K) bits each GD's window carries with the UAV at the W points of `traj_BW2`, one per
    window slot in order (the same accumulation as `capacity_from_rates`)."""
    return _accumulate(world, trajectory_rates(world, traj_BW2, shadow_db_BWK))


def _accumulate(world: World, r_BWK: np.ndarray) -> np.ndarray:
    """(B, K) Σ_w r[w]·Δt, slot by slot in window order — as `core.advance` delivers the bits."""
    acc = np.zeros((r_BWK.shape[0], world.num_gds))
    dt = world.cfg.flight.slot_s
    for w in range(r_BWK.shape[1]):
        acc = acc + r_BWK[:, w] * dt
    return acc


def period_capacity(world: World, traj_BN2: np.ndarray, shadow_db_BNK: np.ndarray | None = None) -> np.ndarray:
    """(B, P, K) bits each GD could deliver in each period's window along the trajectory."""
    return capacity_from_rates(world, trajectory_rates(world, traj_BN2, shadow_db_BNK))


def feasible_share(world: World, traj_N2: np.ndarray | None = None) -> dict[float, float]:
    """Share of (GD, period) pairs, over periods that have a decision, for which each ratio's
    payload ω·D fits the window capacity along `traj_N2` (default: the reference path);
    with shadowing, over the shadowing of episode seed 0."""
    traj = world.ref_xy_N2 if traj_N2 is None else np.asarray(traj_N2)
    cap = period_capacity(world, traj[None], episode_shadowing(world, [0]))[0]
    periods = [p for p in range(world.schedule.num_periods) if world.schedule.decision_slot(p) is not None]
    cap = cap[periods]
    d = world.cfg.offload.payload_bits
    return {float(w): float(np.mean(w * d <= cap)) for w in world.ratios_W}
