"""What `marl-uav scenario` reports about a scenario's geometry (no episode data needed).

* GD positions and the reference path's length;
* the feasibility table: the share of (GD, period) pairs for which each ratio ω ∈ Ω fits the
  upload window's capacity with the UAV on the reference path (sim `feasibility`, which sums the
  window's rates exactly as `advance` does);
* the RMS deviation needed to serve each GD (DESIGN §2 asks whether the d_max sweep binds).

Construction of "a flight that serves GD k" (ours): a *detour* flight follows the reference path
(heading for the next checkpoint q_ref[n+1]), leaves it at slot s, heads straight for GD k for L
slots (travel, then loitering over it: heading for a point within vΔt overshoots and comes back),
then chases the reference checkpoints again; the sim's return rule brings it home in time. GD k
is *served* if its largest ratio ω_max is feasible in at least one period along the flown
trajectory. Every (s, L) ∈ [0, N)² is flown at once through the batched sim (same physics);
the reported figure is the smallest d_dev = sqrt(mean_n ‖q[n] − q_ref[n]‖²) over the serving
flights. The farthest GD is the one farthest from the reference path; a "loiter" flight that
heads for it from the start for the whole mission bounds the deviation worth flying for it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marl_uav.config import ScenarioConfig
from marl_uav.logits.synthetic import synthetic_table
from marl_uav.palette import gd_label
from marl_uav.sim import advance, decide, reset
from marl_uav.sim.feasibility import episode_shadowing, feasible_share, period_capacity
from marl_uav.sim.geometry import path_deviation, path_length, reference_polyline
from marl_uav.sim.world import World


def geometry_world(cfg: ScenarioConfig) -> World:
    """A World for geometry questions: a tiny synthetic logit table (the data never matter here,
    so `marl-uav scenario` works before any table is built)."""
    table = synthetic_table(ratios=cfg.offload.nonzero_ratios, samples_per_split=max(8, cfg.num_gds), seed=0)
    return World.build(cfg, table=table)


def fly_toward(world: World, targets_BN2: np.ndarray) -> np.ndarray:
    """(B, N, 2) trajectories of B flights that head, at each slot n, for targets_BN2[:, n]
    (no offloading), flown by the sim (the return rule included)."""
    b = targets_BN2.shape[0]
    st = reset(world, [0] * b)
    none = np.zeros((b, world.num_gds), dtype=bool)
    idx = np.zeros((b, world.num_gds), dtype=np.int64)
    while st.slot < world.num_slots:
        n = st.slot
        if world.schedule.is_decision(n):
            decide(world, st, none, idx)
        d = targets_BN2[:, n] - st.q_B2
        theta = np.arctan2(d[:, 1], d[:, 0])
        advance(world, st, theta)
    return st.traj_BN2


@dataclass(frozen=True)
class ServeReport:
    gd: int
    distance_to_path_m: float
    rms_m: float | None
    """Smallest d_dev of a serving detour flight (None: no detour serves it)."""
    leave_slot: int | None
    detour_slots: int | None
    loiter_rms_m: float
    """d_dev of heading for the GD for the whole mission."""


def serve_reports(world: World) -> list[ServeReport]:
    """Per GD: the smallest RMS deviation of a detour flight that makes its ω_max upload feasible."""
    n = world.num_slots
    ref = world.ref_xy_N2
    poly = reference_polyline(world.cfg)
    # follow the path = head for the next checkpoint
    follow_N2 = np.vstack([ref[1:], ref[-1:]])
    s_grid, l_grid = np.meshgrid(np.arange(n), np.arange(0, n + 1), indexing="ij")  # L = 0: just follow
    s_b, l_b = s_grid.ravel(), l_grid.ravel()
    slots = np.arange(n)
    detour_BN = (slots[None, :] >= s_b[:, None]) & (slots[None, :] < (s_b + l_b)[:, None])
    need = world.ratios_W[-1] * world.cfg.offload.payload_bits
    periods = [p for p in range(world.schedule.num_periods) if world.schedule.decision_slot(p) is not None]
    out = []
    for k, gd in enumerate(world.gd_xy_K2):
        targets = np.where(detour_BN[:, :, None], gd[None, None, :], follow_N2[None])
        traj = fly_toward(world, targets)
        cap = period_capacity(world, traj, episode_shadowing(world, [0]))[:, periods, k]  # shadowing: episode 0's
        served = (cap >= need).any(axis=1)
        dev = path_deviation(traj, ref)
        loiter = fly_toward(world, np.broadcast_to(gd, (1, n, 2)).copy())
        dist = float(np.min(np.hypot(poly[:, 0] - gd[0], poly[:, 1] - gd[1])))
        if served.any():
            i = int(np.argmin(np.where(served, dev, np.inf)))
            out.append(
                ServeReport(k, dist, float(dev[i]), int(s_b[i]), int(l_b[i]), float(path_deviation(loiter, ref)[0]))
            )
        else:
            out.append(ServeReport(k, dist, None, None, None, float(path_deviation(loiter, ref)[0])))
    return out


def max_deviation(world: World) -> tuple[float, float]:
    """(largest d_dev of 72 straight out-and-back flights — constant heading, the return rule
    brings them home —, an upper bound on d_dev for any flight: ‖q[n] − q_ref[n]‖ ≤
    min(n·vΔt + ‖q_start − q_ref[n]‖, (N−1−n)·vΔt + ‖q_end − q_ref[n]‖))."""
    n = world.num_slots
    ref = world.ref_xy_N2
    step = world.cfg.flight.step_m
    phi = np.linspace(0.0, 2 * np.pi, 72, endpoint=False)
    far = world.start_2 + 1e7 * np.stack([np.cos(phi), np.sin(phi)], axis=1)
    traj = fly_toward(world, np.repeat(far[:, None, :], n, axis=1))
    slots = np.arange(n)
    ub = np.minimum(
        slots * step + np.linalg.norm(ref - world.start_2, axis=1),
        (n - 1 - slots) * step + np.linalg.norm(ref - world.end_2, axis=1),
    )
    return float(path_deviation(traj, ref).max()), float(np.sqrt(np.mean(ub**2)))


def detour_trajectory(world: World, report: ServeReport) -> np.ndarray | None:
    """(N, 2) the detour flight a `ServeReport` describes (None if the GD is not servable)."""
    if report.leave_slot is None or report.detour_slots is None:
        return None
    n = world.num_slots
    follow = np.vstack([world.ref_xy_N2[1:], world.ref_xy_N2[-1:]])
    slots = np.arange(n)
    on = (slots >= report.leave_slot) & (slots < report.leave_slot + report.detour_slots)
    return fly_toward(world, np.where(on[:, None], world.gd_xy_K2[report.gd], follow)[None])[0]


def per_gd_feasibility(world: World) -> np.ndarray:
    """(K, |Ω|) share of periods in which each ratio is feasible for each GD, UAV on the path."""
    cap = period_capacity(world, world.ref_xy_N2[None], episode_shadowing(world, [0]))[0]  # as feasible_share
    periods = [p for p in range(world.schedule.num_periods) if world.schedule.decision_slot(p) is not None]
    cap = cap[periods]  # (P, K)
    need_W = world.ratios_W * world.cfg.offload.payload_bits
    return np.mean(need_W[None, None, :] <= cap[:, :, None], axis=0)


def report_text(cfg: ScenarioConfig, world: World | None = None) -> str:
    """The text `marl-uav scenario` prints."""
    world = geometry_world(cfg) if world is None else world
    lines: list[str] = []
    f, t, o = cfg.flight, cfg.timing, cfg.offload
    lines.append(
        f"scenario: K = {cfg.num_gds} GDs (seed {cfg.seed}), U = {o.max_offload}, N = {f.num_slots} slots of "
        f"{f.slot_s:g} s, N_sync = {t.n_sync}, N_local = {t.n_local}, v = {f.speed_mps:g} m/s, H = {f.altitude_m:g} m, "
        f"D = {o.payload_bits / 1e6:g} Mbit"
    )
    lines.append("GD positions (m):")
    for k, (x, y) in enumerate(world.gd_xy_K2):
        lines.append(f"  {gd_label(k)}: ({x:8.1f}, {y:8.1f})")
    lines.append(
        f"reference path: {cfg.path.kind}, length {path_length(reference_polyline(cfg)):.1f} m "
        f"(flyable in the mission: {f.step_m * (f.num_slots - 1):.1f} m); "
        f"{f.num_slots} checkpoints, spacing {path_length(world.ref_xy_N2) / (f.num_slots - 1):.1f} m"
    )
    share = feasible_share(world)
    lines.append("feasibility along the reference path (share of (GD, period) pairs where ω·D fits the window):")
    lines.append("  " + "  ".join(f"ω={w:<5g}" for w in share))
    lines.append("  " + "  ".join(f"{100 * v:6.1f}%" for v in share.values()))
    per = per_gd_feasibility(world)
    lines.append("  per GD (share of periods):")
    for k in range(world.num_gds):
        lines.append(f"  {gd_label(k)}: " + "  ".join(f"{100 * v:6.1f}%" for v in per[k]))
    reps = serve_reports(world)
    lines.append(
        f"RMS deviation to serve each GD at ω_max = {world.ratios_W[-1]:g} in one period (best detour flight: "
        "leave the path at slot s, head for the GD for L slots, rejoin):"
    )
    for r in reps:
        best = (
            f"{r.rms_m:7.1f} m (s = {r.leave_slot}, L = {r.detour_slots})"
            if r.rms_m is not None
            else "not reachable by a detour"
        )
        lines.append(
            f"  {gd_label(r.gd)}: {r.distance_to_path_m:6.1f} m from the path; needs d_dev {best}; "
            f"loitering over it all mission: {r.loiter_rms_m:.1f} m"
        )
    far = max(reps, key=lambda r: r.distance_to_path_m)
    need = [r.rms_m for r in reps if r.rms_m is not None]
    worst = max(need) if need else float("nan")
    lines.append(
        f"farthest GD from the path: {gd_label(far.gd)} ({far.distance_to_path_m:.1f} m): serving it needs "
        f"d_dev >= {far.rms_m if far.rms_m is not None else float('nan'):.1f} m; "
        f"the most any GD needs: {worst:.1f} m"
    )
    follow = fly_toward(world, np.vstack([world.ref_xy_N2[1:], world.ref_xy_N2[-1:]])[None])
    follow_dev = float(path_deviation(follow, world.ref_xy_N2)[0])
    lines.append(
        f"(just following the path already costs d_dev {follow_dev:.1f} m: "
        f"checkpoints are {path_length(world.ref_xy_N2) / (f.num_slots - 1):.1f} m apart, the UAV flies "
        f"{f.step_m:g} m a slot)"
    )
    straight, bound = max_deviation(world)
    lines.append(
        f"largest d_dev of a straight out-and-back flight: {straight:.1f} m; "
        f"no flight can exceed {bound:.1f} m "
        "(reach bound: n·vΔt out, (N−1−n)·vΔt back)"
    )
    for d in (400.0, 600.0, 800.0, 1000.0):
        if worst > d:
            verdict = "binds: some GD needs more deviation than this to be served"
        elif bound <= d:
            verdict = f"never binds: no flight at all can deviate this much (bound {bound:.0f} m)"
        else:
            verdict = (
                f"does not bind for serving any GD (slack {d - worst:.0f} m), "
                "only flights that wander farther than any GD needs"
            )
        lines.append(f"  d_max = {d / 1000:.1f} km: {verdict}")
    return "\n".join(lines)
