"""Observation, UAV observation and global state vectors, with their bounds.

o[n] = (n/N, q[n] normalised by the area, t_1..t_K / log C) — the paper's o[n] — optionally
followed by per-GD rates / r_max and GD positions relative to the UAV (normalised by the area)
(`observation.extra_features`), then by each GD's duty-path outlook for the current period
(`observation.outlook`: `duty_outlook`, or `flight_outlook` with `observation.outlook_of = flight`,
or the declared plan's `plan_outlook` with `observation.outlook_of = plan`).
The UAV's observation appends the current period's ξ (K) and ω (K). The global state (for
centralised critics) appends, to the UAV observation, the per-GD rates and the delivered bits
of the current window as a fraction of D.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from marl_uav.sim.channel import rates_fast
from marl_uav.sim.feasibility import period_capacity, window_capacity
from marl_uav.sim.offload import max_feasible_ratio_index
from marl_uav.sim.state import BatchState
from marl_uav.sim.world import World, slot_rates


@dataclass(frozen=True, eq=False)
class ObsLayout:
    """Sizes and bounds of the three vectors, computed from the config only."""

    obs_low: np.ndarray
    obs_high: np.ndarray
    uav_low: np.ndarray
    uav_high: np.ndarray
    state_low: np.ndarray
    state_high: np.ndarray

    @property
    def obs_dim(self) -> int:
        return len(self.obs_low)

    @property
    def uav_dim(self) -> int:
        return len(self.uav_low)

    @property
    def state_dim(self) -> int:
        return len(self.state_low)

    @classmethod
    def of(cls, world: World) -> ObsLayout:
        cfg = world.cfg
        k = cfg.num_gds
        cx, cy = cfg.area.center
        hx, hy = cfg.area.half_extent
        # Reachable set: within the ellipse dist(start,q) + dist(q,end) ≤ vΔt(N−1); its bounding box.
        reach = cfg.flight.step_m * (cfg.flight.num_slots - 1) / 2
        mx = (cfg.flight.start[0] + cfg.flight.end[0]) / 2
        my = (cfg.flight.start[1] + cfg.flight.end[1]) / 2
        q_lo = np.array([(mx - reach - cx) / hx, (my - reach - cy) / hy])
        q_hi = np.array([(mx + reach - cx) / hx, (my + reach - cy) / hy])
        lo = [np.zeros(1), q_lo, np.zeros(k)]
        hi = [np.ones(1), q_hi, np.ones(k)]
        rate_hi = world.rate_bound / world.max_rate  # 1 without shadowing; above it with
        if cfg.observation.extra_features:
            gd = world.gd_xy_K2
            rel_lo = np.stack([(gd[:, 0] - (mx + reach)) / hx, (gd[:, 1] - (my + reach)) / hy], 1).ravel()
            rel_hi = np.stack([(gd[:, 0] - (mx - reach)) / hx, (gd[:, 1] - (my - reach)) / hy], 1).ravel()
            lo += [np.zeros(k), rel_lo]
            hi += [np.full(k, rate_hi), rel_hi]
        if cfg.observation.outlook:
            lo += [np.zeros(2 * k)]
            hi += [np.ones(2 * k)]
        obs_lo, obs_hi = np.concatenate(lo), np.concatenate(hi)
        ratio_max = float(world.ratios_W[-1])
        uav_lo = np.concatenate([obs_lo, np.zeros(2 * k)])
        uav_hi = np.concatenate([obs_hi, np.ones(k), np.full(k, ratio_max)])
        cap = world.rate_bound * cfg.flight.slot_s * world.max_window_slots / cfg.offload.payload_bits
        st_lo = np.concatenate([uav_lo, np.zeros(2 * k)])
        st_hi = np.concatenate([uav_hi, np.full(k, rate_hi), np.full(k, cap)])
        f32 = np.float32
        return cls(
            obs_lo.astype(f32),
            obs_hi.astype(f32),
            uav_lo.astype(f32),
            uav_hi.astype(f32),
            st_lo.astype(f32),
            st_hi.astype(f32),
        )


_OUTLOOKS: weakref.WeakKeyDictionary[World, np.ndarray] = weakref.WeakKeyDictionary()


def duty_outlook(world: World) -> np.ndarray:
    """(P, 2K) float32 outlook columns of each period: per GD, cap / (cap + ω_max·D) and the
    largest ratio whose payload ω·D fits cap, over ω_max, where cap is the bits GD k's window in
    that period carries with the UAV on its reference path under the mean channel
    (`feasibility.period_capacity` without shadowing — the same accumulation the simulator
    delivers). It depends on the scenario only, so it is computed once per world."""
    cached = _OUTLOOKS.get(world)
    if cached is not None:
        return cached
    out = plan_outlook(world, world.ref_xy_N2[None])[0]
    out.setflags(write=False)
    _OUTLOOKS[world] = out
    return out


def flight_outlook(world: World, st: BatchState) -> np.ndarray:
    """(B, 2K) float32 outlook columns of the current period (`observation.outlook_of = flight`):
    `duty_outlook`'s two columns, with cap the bits GD k's window carries if the UAV keeps its
    current offset from the reference path — window slot s at ref[s] + (q[n] − ref[n]) — under
    the mean channel (`feasibility.window_capacity`, the simulator's accumulation). Causal: q[n]
    and the duty only. On the path (q[n] = ref[n]) it is `duty_outlook`'s row to rounding."""
    n = min(st.slot, world.num_slots - 1)
    ref = world.ref_xy_N2
    win = np.asarray(world.schedule.window_slots(world.schedule.period_of(n)), dtype=np.intp)
    traj_BW2 = st.q_B2[:, None, :] + (ref[win] - ref[n])[None]
    return _outlook_columns(world, window_capacity(world, traj_BW2, _mean_channel(world, len(win))))


def plan_outlook(world: World, traj_BN2: np.ndarray) -> np.ndarray:
    """(B, P, 2K) float32 outlook columns of every period along the planned flights `traj_BN2`:
    `duty_outlook`'s columns with cap each GD's window capacity on the plan under the mean channel
    (`feasibility.period_capacity`). `plan_outlook(world, ref[None])[0]` is `duty_outlook(world)`."""
    b = traj_BN2.shape[0]
    cap_BPK = period_capacity(world, traj_BN2, _mean_channel(world, world.num_slots))
    p, k = cap_BPK.shape[1:]
    return _outlook_columns(world, cap_BPK.reshape(b * p, k)).reshape(b, p, 2 * k)


def declare_plan(world: World, st: BatchState, traj_BN2: np.ndarray) -> None:
    """Declare, before the first slot, the flight each episode's UAV will fly (B, N, 2): with
    `observation.outlook_of = plan` the outlook columns then follow it (`plan_outlook`). A plan
    is what the UAV knows of its own open-loop flight; the sim does not make the UAV fly it."""
    traj = np.asarray(traj_BN2, dtype=np.float64)
    if st.slot != 0:
        raise ValueError(
            f"declare_plan: a flight plan is declared at slot 0, before the episode runs; at slot {st.slot}"
        )
    if traj.shape != (st.batch, world.num_slots, 2):
        raise ValueError(
            f"declare_plan: expected plans of shape ({st.batch}, {world.num_slots}, 2) (one flight per episode), "
            f"got {traj.shape}"
        )
    if not np.all(np.isfinite(traj)):
        raise ValueError("declare_plan: the plans hold non-finite positions")
    st.plan_outlook_BPC = plan_outlook(world, traj)


def _mean_channel(world: World, slots: int) -> np.ndarray | None:
    """The outlook's channel: the mean one — a zero shadowing draw where the scenario shadows."""
    return None if world.cfg.channel.shadowing_db == 0.0 else np.zeros((1, slots, world.num_gds))


def _outlook_columns(world: World, cap_XK: np.ndarray) -> np.ndarray:
    """(X, 2K) float32: cap / (cap + ω_max·D), then the largest fitting ratio over ω_max."""
    ratios = world.ratios_W
    d = world.cfg.offload.payload_bits
    full = float(ratios[-1]) * d
    fit_XK = ratios[max_feasible_ratio_index(cap_XK, ratios, d)] / float(ratios[-1])
    return np.concatenate([cap_XK / (cap_XK + full), fit_XK], axis=1).astype(np.float32)


def ratio_fractions(world: World) -> tuple[float, ...]:
    """Every ratio over ω_max as the outlook's fitting-ratio column holds it (float32 values):
    ratio i fits GD k this period iff ratio_fractions[i] ≤ that column (`train.expert_mask`)."""
    ratios = world.ratios_W
    return tuple(float(x) for x in (ratios / float(ratios[-1])).astype(np.float32))


def observation(world: World, st: BatchState) -> np.ndarray:
    """(B, obs_dim) float32 global observation o[n]."""
    # Hot path: each part is computed in float64 as before and cast once, on assignment, into
    # one float32 buffer (the same values concatenate + astype would give, fewer calls).
    c = world.hot
    q = st.q_B2
    b = q.shape[0]
    k = c.num_gds
    slot = st.slot
    period = c.period_of[min(slot, c.num_slots - 1)]
    cols = world.cfg.observation.per_gd_columns
    out = np.empty((b, 3 + cols * k), dtype=np.float32)
    out[:, 0] = slot / c.num_slots
    out[:, 1:3] = (q - c.center_2) / c.half_2
    if c.observe_entropy:
        # t / log C, clipped to [0, 1] (float16 table rounding can exceed log C by 1e-4);
        # precomputed per sample in `world.hot`
        out[:, 3 : 3 + k] = c.entropy_obs_S[st.samples_BPK[:, period, :]]
    else:
        out[:, 3 : 3 + k] = 0.0
    if c.extra_features:
        if c.fast_channel:
            r = rates_fast(q, world.gd_xy_K2, c.altitude_sq, c.snr_at_1m, c.bandwidth_hz)
        else:
            r = slot_rates(world, q, slot, st.shadow_db_BNK)
        out[:, 3 + k : 3 + 2 * k] = r / c.max_rate
        out[:, 3 + 2 * k : 3 + 4 * k] = ((world.gd_xy_K2[None] - q[:, None, :]) / c.half_2).reshape(b, -1)
    if world.cfg.observation.outlook:
        of = world.cfg.observation.outlook_of
        if of == "flight":
            out[:, 3 + (cols - 2) * k :] = flight_outlook(world, st)
        elif of == "plan" and st.plan_outlook_BPC is not None:
            out[:, 3 + (cols - 2) * k :] = st.plan_outlook_BPC[:, period]
        else:
            out[:, 3 + (cols - 2) * k :] = duty_outlook(world)[period]
    return out


def uav_observation(world: World, st: BatchState, obs_BD: np.ndarray | None = None) -> np.ndarray:
    """(B, uav_dim): o[n] ⊕ ξ ⊕ ω of the current period."""
    o = observation(world, st) if obs_BD is None else obs_BD
    b, d = o.shape
    k = world.hot.num_gds
    out = np.empty((b, d + 2 * k), dtype=np.float32)
    out[:, :d] = o
    out[:, d : d + k] = st.selected_BK
    out[:, d + k :] = world.ratios_W[st.ratio_idx_BK] * st.selected_BK
    return out


def global_state(world: World, st: BatchState) -> np.ndarray:
    """(B, state_dim): UAV observation ⊕ rates / r_max ⊕ delivered bits / D."""
    c = world.hot
    u = uav_observation(world, st)
    b, d = u.shape
    k = c.num_gds
    out = np.empty((b, d + 2 * k), dtype=np.float32)
    out[:, :d] = u
    if c.fast_channel:
        r = rates_fast(st.q_B2, world.gd_xy_K2, c.altitude_sq, c.snr_at_1m, c.bandwidth_hz)
    else:
        r = slot_rates(world, st.q_B2, st.slot, st.shadow_db_BNK)
    out[:, d : d + k] = r / c.max_rate
    out[:, d + k :] = st.delivered_BK / c.payload_bits
    return out
