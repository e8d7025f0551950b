"""The simulator's transition: reset, the per-period offloading decision, and one slot's advance.

Pure numpy over B episodes in lockstep. This is the only place the model's equations are
applied (mobility, channel, upload success, inference outcome, reward); the AEC, parallel,
joint-gym and trainer paths all call these functions.

Order inside slot n: (at a decision slot) `decide` sets ξ, ω; then `advance(θ)`:
 1. rate r[n] at q[n] (the channel model, slot n's shadowing); if n is in the period's window,
    add r[n]·Δt to each GD's delivered bits;
 2. if n ends a period: each offloading GD succeeds iff delivered ≥ ω·D; its answer is p^s(ω)
    if so, else p^d; cross-entropy and correctness are read from the precomputed outcomes;
 3. reward r[n] = −Σ_k L_k·[n ends a period] − λ·‖q[n] − q_ref[n]‖² (km²), L_k the answer's
    cross-entropy (the paper's), or 1 if it is wrong (`reward.inference = errors`), or its
    expected error given the local entropy (`expected_errors`; `World.loss_SO`);
 4. move q[n] → q[n+1] with the return rule (no move after the last slot);
 5. at a period's end, clear ξ, ω and the delivered bits for the next period.

Types are strict (the envs check actions the same way): seeds follow `rng.check_seed` (the
envs' rule), `selected_BK` must be boolean, `ratio_idx_BK` integer, headings real numbers.
Advancing a decision slot without calling `decide` is a rule, not an error: ξ stays all False,
i.e. no GD offloads that period and every GD answers locally (the local-only baseline relies on
it; `decide` with an all-False selection says the same explicitly).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from marl_uav.sim.channel import draw_shadowing, rates_fast
from marl_uav.sim.data import fill_samples_batch
from marl_uav.sim.geometry import deviation_sq
from marl_uav.sim.mobility import step_positions
from marl_uav.sim.offload import outcome_option, upload_bits
from marl_uav.sim.rng import check_seed
from marl_uav.sim.state import BatchState
from marl_uav.sim.world import World, slot_rates

M2_PER_KM2 = 1e6


@dataclass(frozen=True, eq=False)
class SlotResult:
    """What happened in one slot, per episode. Period fields are zero except at a period's end."""

    slot: int
    rate_BK: np.ndarray
    deviation_sq_B: np.ndarray
    """‖q[n] − q_ref[n]‖² in m²."""
    reward_inference_B: np.ndarray
    reward_deviation_B: np.ndarray
    reward_B: np.ndarray
    period_end: bool
    offloaded_BK: np.ndarray
    upload_ok_BK: np.ndarray
    correct_BK: np.ndarray
    ce_BK: np.ndarray
    returned_B: np.ndarray
    """The return rule overrode the heading of this slot's move."""
    done: bool

    @classmethod
    def _fast(
        cls,
        slot: int,
        rate_BK: np.ndarray,
        deviation_sq_B: np.ndarray,
        reward_inference_B: np.ndarray,
        reward_deviation_B: np.ndarray,
        reward_B: np.ndarray,
        period_end: bool,
        offloaded_BK: np.ndarray,
        upload_ok_BK: np.ndarray,
        correct_BK: np.ndarray,
        ce_BK: np.ndarray,
        returned_B: np.ndarray,
        done: bool,
    ) -> SlotResult:
        """Build without the frozen dataclass's per-field `object.__setattr__` (hot path)."""
        obj = cls.__new__(cls)
        obj.__dict__.update(
            slot=slot,
            rate_BK=rate_BK,
            deviation_sq_B=deviation_sq_B,
            reward_inference_B=reward_inference_B,
            reward_deviation_B=reward_deviation_B,
            reward_B=reward_B,
            period_end=period_end,
            offloaded_BK=offloaded_BK,
            upload_ok_BK=upload_ok_BK,
            correct_BK=correct_BK,
            ce_BK=ce_BK,
            returned_B=returned_B,
            done=done,
        )
        return obj


def local_inference_reward(world: World, st: BatchState, period: int) -> np.ndarray:
    """(B,) −Σ_k L_k of the *local* answers of `period`'s samples (`World.loss_SO`): the
    inference reward that period gives when nobody offloads. It does not depend on any decision
    (the samples are exogenous), so a learner may subtract it from the period's reward as a
    baseline."""
    samples = st.samples_BPK[:, period, :]
    return -world.loss_SO[samples, 0].sum(axis=1)


def check_state(world: World, st: BatchState, where: str) -> None:
    """ValueError unless `st` has `world`'s shape (N slots, K GDs): a state `reset` made for
    another World is refused, not reshaped."""
    if not isinstance(st, BatchState):
        raise ValueError(f"{where}: expected a BatchState from marl_uav.sim.reset, got {type(st).__name__}")
    n, k = st.traj_BN2.shape[1], st.delivered_BK.shape[1]
    if (n, k) != (world.num_slots, world.num_gds):
        raise ValueError(
            f"{where}: the state has N = {n} slots and K = {k} GDs, but this World has N = {world.num_slots}, "
            f"K = {world.num_gds}; pass the state reset(world, …) made for this World"
        )


def reset(world: World, seeds: Sequence[int]) -> BatchState:
    """B fresh episodes, one per seed (the seed drives the episode's data stream)."""
    if isinstance(seeds, (str, bytes)) or not isinstance(seeds, Sequence | np.ndarray):
        raise ValueError(f"reset: seeds must be a sequence of episode seeds (e.g. [0, 1]), got {seeds!r}")
    seeds = tuple(check_seed(s, f"reset: seeds[{i}]") for i, s in enumerate(seeds))
    b, k, n = len(seeds), world.num_gds, world.num_slots
    if b < 1:
        raise ValueError("reset needs at least one episode seed")
    p = world.schedule.num_periods
    samples = np.empty((b, p, k), dtype=np.result_type(*world.pools))
    fill_samples_batch(world.pools, p, seeds, samples)
    traj = np.zeros((b, n, 2))
    traj[:, 0] = world.start_2
    return BatchState(
        slot=0,
        q_B2=np.repeat(world.start_2[None], b, axis=0),
        traj_BN2=traj,
        samples_BPK=samples,
        selected_BK=np.zeros((b, k), dtype=bool),
        ratio_idx_BK=np.zeros((b, k), dtype=np.int64),
        delivered_BK=np.zeros((b, k)),
        seeds=seeds,
        shadow_db_BNK=draw_shadowing(seeds, n, k, world.cfg.channel.shadowing_db),
    )


def decide(world: World, st: BatchState, selected_BK: np.ndarray, ratio_idx_BK: np.ndarray) -> None:
    """Set the period's offloading decision ξ and ratio indices (valid only at a decision slot).

    `ratio_idx_BK` of unselected GDs is ignored (set to 0). A period is decided once: a second
    `decide` in the same slot is a ValueError (it would overwrite the first silently)."""
    check_state(world, st, "decide")
    if not world.schedule.is_decision(st.slot):
        raise ValueError(f"slot {st.slot} is not a decision slot")
    if st.decided_slot == st.slot:
        raise ValueError(f"decide: slot {st.slot}'s decision is already set; a period is decided once, then advance")
    sel, idx = np.asarray(selected_BK), np.asarray(ratio_idx_BK)
    if sel.dtype != np.bool_:
        raise ValueError(f"decide: selected must be a boolean array (e.g. top_u(scores, U)), got dtype {sel.dtype}")
    if idx.dtype.kind not in "iu":
        raise ValueError(f"decide: ratio_idx must be an integer array of indices into Ω, got dtype {idx.dtype}")
    idx = idx.astype(np.int64, copy=False)
    shape = (st.batch, world.num_gds)
    if sel.shape != shape or idx.shape != shape:
        raise ValueError(f"decide: expected selected and ratio_idx of shape {shape}, got {sel.shape}, {idx.shape}")
    u = world.cfg.offload.max_offload
    if (sel.sum(axis=1) > u).any():
        raise ValueError(f"decide: at most U = {u} GDs may be selected, got {sel.sum(axis=1).max()}")
    if ((idx < 0) | (idx >= len(world.ratios_W))).any():
        raise ValueError(f"decide: ratio indices must lie in [0, {len(world.ratios_W)}), got {idx.min()}..{idx.max()}")
    st.selected_BK = sel.copy()
    st.ratio_idx_BK = np.where(sel, idx, 0)
    st.decided_slot = st.slot


def advance(world: World, st: BatchState, theta_B: np.ndarray) -> SlotResult:
    """Run slot `st.slot` with headings θ (rad) and move to the next slot."""
    # Hot path (called every slot, often with B = 1): constants come from `world.hot`, so the
    # cost is the numpy operations themselves; the operations and their order are those of
    # `channel.rates`, `geometry.deviation_sq` and `mobility.step_positions`.
    n = st.slot
    c = world.hot
    if st.traj_BN2.shape[1] != c.num_slots or st.delivered_BK.shape[1] != c.num_gds:
        check_state(world, st, "advance")
    if n >= c.num_slots:
        raise ValueError("the mission is over: reset before advancing")
    theta = np.asarray(theta_B)
    if theta.dtype.kind not in "fiu":
        raise ValueError(f"advance: headings must be real numbers (rad), got dtype {theta.dtype}")
    theta = theta.astype(np.float64, copy=False)
    b = st.q_B2.shape[0]
    if theta.shape != (b,):
        raise ValueError(f"advance: expected headings of shape ({b},), got {theta.shape}")
    if not (math.isfinite(theta[0]) if b == 1 else np.isfinite(theta).all()):
        raise ValueError("advance: headings must be finite")
    q = st.q_B2
    if c.fast_channel:
        r = rates_fast(q, world.gd_xy_K2, c.altitude_sq, c.snr_at_1m, c.bandwidth_hz)
    else:
        r = slot_rates(world, q, n, st.shadow_db_BNK)
    if c.in_window[n]:
        st.delivered_BK = st.delivered_BK + r * c.slot_s
    if b == 1:  # the same IEEE operations on Python floats (see geometry.deviation_sq)
        qx, qy = q[0].tolist()
        rx, ry = c.ref_xy[n]
        dx, dy = qx - rx, qy - ry
        d = dx * dx + dy * dy
        dev = np.array([d])
        r_dev = np.array([-c.deviation_weight * d / M2_PER_KM2])
    else:
        dev = deviation_sq(q, world.ref_xy_N2[n])
        r_dev = -c.deviation_weight * dev / M2_PER_KM2
    k = c.num_gds
    end = c.period_end[n]
    if end:
        needed = upload_bits(world.ratios_W[st.ratio_idx_BK], c.payload_bits)
        option, offloaded, ok = outcome_option(st.selected_BK, st.ratio_idx_BK, st.delivered_BK, needed)
        samples = st.samples_BPK[:, c.period_of[n], :]
        ce = world.outcomes.ce_SO[samples, option]
        correct = world.outcomes.correct_SO[samples, option]
        r_inf = -world.loss_SO[samples, option].sum(axis=1)  # −Σ_k CE_k by default (reward.inference)
    else:
        offloaded = ok = correct = np.zeros((b, k), dtype=bool)
        ce = np.zeros((b, k))
        r_inf = np.zeros(b)
    if n < c.num_slots - 1:
        q_next, returned = step_positions(q, theta, n, num_slots=c.num_slots, step_m=c.step_m, end_2=c.end_2)
        st.traj_BN2[:, n + 1] = q_next
        st.q_B2 = q_next
    else:
        returned = np.zeros(b, dtype=bool)
    if end:
        st.selected_BK = np.zeros((b, k), dtype=bool)
        st.ratio_idx_BK = np.zeros((b, k), dtype=np.int64)
        st.delivered_BK = np.zeros((b, k))
    st.slot = n + 1
    return SlotResult._fast(
        n, r, dev, r_inf, r_dev, r_inf + r_dev, end, offloaded, ok, correct, ce, returned, st.slot >= c.num_slots
    )
