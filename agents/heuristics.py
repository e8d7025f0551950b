"""Heuristic and privileged batched parts: the paper's FT and GI pieces, random agents, the genie.

Every part implements a protocol of `agents.base` (HeadingPart / RouterPart / ExpertPart, or a
whole TeamPolicy) over B episodes at once, reading the simulator's `World` and `BatchState`.
Heuristics may read privileged state (rates, positions); the genie reads the labels (through
`world.outcomes`). Nothing here re-implements physics: rates come from `marl_uav.sim.channel`,
capacities from `marl_uav.sim.offload`, outcomes from `world.outcomes`.

* `ReferenceFollower` — FT's UAV: heads for the next reference checkpoint.
* `ServeSelected` — a simple flying baseline: toward the selected GDs while their window is open,
  else the duty path.
* `TrajectoryReplay` — re-flies recorded trajectories (to evaluate a bound on a policy's path).
* `GreedyEntropyRouter` — GI's router: the U GDs with the highest local entropy.
* `MaxFeasibleRatio` — GI's experts: the largest ω the *current* rate supports over the window.
* `LocalOnly`, `FixedRatio` — constant experts (ω = 0: nobody offloads; a fixed index).
* `RandomHeading`, `RandomRouter`, `RandomExperts` — seeded by `reset(seed)` (named streams).
* `GenieTeam` — knows the labels; each period picks the ≤ U GDs and ratios that maximise the
  number of correct answers (ties: lower total cross-entropy), optionally restricted to uploads
  feasible along given trajectories.
* `ExpectedGain`, `BayesForesightTeam` — label-free: the expected gain in correct answers of
  each option per local-entropy bin (fitted on one split, DRL-train in evaluation); each period
  the top-U GDs by expected gain, each at its best ratio feasible along a known flight.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from agents.base import HeadingPart
from marl_uav.sim.channel import rates
from marl_uav.sim.data import Outcomes, entropy_bins
from marl_uav.sim.feasibility import period_capacity
from marl_uav.sim.mobility import step_positions
from marl_uav.sim.offload import max_feasible_ratio_index, top_u, window_capacity
from marl_uav.sim.rng import stream
from marl_uav.sim.state import BatchState
from marl_uav.sim.world import World

__all__ = [
    "BayesForesightTeam",
    "ExpectedGain",
    "FixedRatio",
    "FlyTo",
    "GenieTeam",
    "GreedyEntropyRouter",
    "LocalOnly",
    "MaxFeasibleRatio",
    "RandomExperts",
    "RandomHeading",
    "RandomRouter",
    "ReferenceFollower",
    "ServeSelected",
    "TrajectoryReplay",
    "current_entropies",
    "trajectory_capacity",
]


def _heading_to(q_B2: np.ndarray, target_B2: np.ndarray) -> np.ndarray:
    d = np.asarray(target_B2, dtype=np.float64) - q_B2
    return np.arctan2(d[:, 1], d[:, 0])


def current_entropies(world: World, st: BatchState) -> np.ndarray:
    """(B, K) local entropies t_k (nats) of the samples the GDs hold in the current period."""
    period = world.schedule.period_of(min(st.slot, world.num_slots - 1))
    return world.outcomes.entropy_S[st.samples_BPK[:, period, :]]


def trajectory_capacity(world: World, traj_BN2: np.ndarray, shadow_db_BNK: np.ndarray | None = None) -> np.ndarray:
    """(B, P, K) bits each GD's window could carry with the UAV flying `traj_BN2` (B, N, 2)
    (with shadowing: the episodes' draws, `BatchState.shadow_db_BNK`).

    Periods without a decision slot (cut short by the mission end) get capacity 0. The sim's
    `period_capacity`, which accumulates exactly as the simulator delivers."""
    traj = np.asarray(traj_BN2, dtype=np.float64)
    n = world.num_slots
    if traj.ndim != 3 or traj.shape[1:] != (n, 2):
        raise ValueError(f"trajectories: expected shape (B, {n}, 2), got {traj.shape}")
    return period_capacity(world, traj, shadow_db_BNK)


# -- headings -------------------------------------------------------------------------------


@dataclass
class ReferenceFollower:
    """FT's UAV: every slot, head for the next reference checkpoint q_ref[n+1].

    The default checkpoints are ~26 m apart but the UAV flies v·Δt = 37.5 m a slot, so it cannot
    sit on them: pointing straight at q_ref[n+1] (`lookahead=False`) overshoots, gains a lead on
    the reference and saw-tooths (d_dev ≈ 21 m on the default path). With `lookahead=True`
    (default) the heading minimises the squared miss of q_ref[n+1] plus that of q_ref[n+2] after
    a greedy second move, over `resolution` candidate headings; the surplus distance is then
    spent sideways in a zig-zag and d_dev ≈ 14 m (pinned by a test). Candidate moves are the
    sim's own (`step_positions`, return rule included)."""

    lookahead: bool = True
    resolution: int = 360
    """Candidate headings for the lookahead (1° by default)."""

    def __post_init__(self) -> None:
        if self.resolution < 4:
            raise ValueError(f"ReferenceFollower.resolution: need >= 4 candidate headings, got {self.resolution}")

    def heading(self, world: World, st: BatchState, *, explore: bool) -> np.ndarray:
        n_slots = world.num_slots
        nxt = min(st.slot + 1, n_slots - 1)
        target = world.ref_xy_N2[nxt]
        if not self.lookahead or st.slot >= n_slots - 1:
            return _heading_to(st.q_B2, np.broadcast_to(target, st.q_B2.shape))
        b, a = st.batch, self.resolution
        cand_A = np.linspace(-np.pi, np.pi, a, endpoint=False)
        step = world.cfg.flight.step_m
        q1, _ = step_positions(
            np.repeat(st.q_B2, a, axis=0),
            np.tile(cand_A, b),
            st.slot,
            num_slots=n_slots,
            step_m=step,
            end_2=world.end_2,
        )
        q1_BA2 = q1.reshape(b, a, 2)
        miss1 = np.sum((q1_BA2 - target) ** 2, axis=-1)
        if st.slot + 2 <= n_slots - 1:
            # After a greedy second move (straight at q_ref[n+2]) the miss is |v·Δt − distance|.
            dist2 = np.linalg.norm(world.ref_xy_N2[st.slot + 2] - q1_BA2, axis=-1)
            miss2 = np.maximum(step - dist2, 0.0) ** 2 + np.maximum(dist2 - step, 0.0) ** 2
        else:
            miss2 = np.zeros_like(miss1)
        return cand_A[np.argmin(miss1 + miss2, axis=1)]


@dataclass
class TrajectoryReplay:
    """Re-flies recorded trajectories (B, N, 2): heads from q[n] toward the recorded q[n+1].

    A recorded move shorter than v·Δt can only be the return rule's final approach (arriving on,
    or staying at, the destination); to reproduce it the replay heads straight *away* from the
    destination, the heading that triggers the return rule whenever any heading does, so the sim
    makes the same move. The episodes of the state must be those of the recording, in order."""

    trajectories_BN2: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.trajectories_BN2, dtype=np.float64)
        if t.ndim != 3 or t.shape[2] != 2:
            raise ValueError(f"TrajectoryReplay.trajectories_BN2: expected shape (B, N, 2), got {t.shape}")
        if not np.all(np.isfinite(t)):
            raise ValueError("TrajectoryReplay.trajectories_BN2: holds non-finite positions")
        self.trajectories_BN2 = t

    def heading(self, world: World, st: BatchState, *, explore: bool) -> np.ndarray:
        t = self.trajectories_BN2
        if t.shape[:2] != (st.batch, world.num_slots):
            raise ValueError(
                f"TrajectoryReplay: recorded trajectories have shape {t.shape}, the batch needs "
                f"({st.batch}, {world.num_slots}, 2)"
            )
        nxt = min(st.slot + 1, world.num_slots - 1)
        target = t[:, nxt]
        step = world.cfg.flight.step_m
        short = np.linalg.norm(target - st.q_B2, axis=1) < step * (1.0 - 1e-9)
        away = 2.0 * st.q_B2 - world.end_2[None, :]  # a point beyond q, on the line from the end
        return _heading_to(st.q_B2, np.where(short[:, None], away, target))


@dataclass
class FlyTo:
    """Heads straight for a fixed point (x, y) and, once within one move of it, circles over it
    (heading advancing by `circle_turn` rad a slot); the return rule brings the UAV home. A
    probe flight: how much path deviation serving one GD costs."""

    target: tuple[float, float]
    circle_turn: float = 2.0

    def heading(self, world: World, st: BatchState, *, explore: bool) -> np.ndarray:
        d = np.asarray(self.target, dtype=np.float64)[None, :] - st.q_B2
        near = np.linalg.norm(d, axis=1) <= world.cfg.flight.step_m
        toward = np.arctan2(d[:, 1], d[:, 0])
        circling = np.angle(np.exp(1j * (toward + np.pi / 2 + self.circle_turn * st.slot)))
        return np.where(near, circling, toward)


@dataclass
class ServeSelected:
    """A simple flying baseline for a learned flight to beat: while a period's upload window is
    open and GDs are selected, head for the selected GDs' centroid (a better uplink for them);
    otherwise fly the duty path (`ReferenceFollower`). The return rule still brings the UAV home;
    it ignores d_max (the deviation penalty prices it)."""

    follower: ReferenceFollower = field(default_factory=ReferenceFollower)

    def heading(self, world: World, st: BatchState, *, explore: bool) -> np.ndarray:
        duty = self.follower.heading(world, st, explore=explore)
        sel = st.selected_BK
        serving = sel.any(axis=1) & bool(world.schedule.in_window_N[min(st.slot, world.num_slots - 1)])
        if not serving.any():
            return duty
        cnt = np.maximum(sel.sum(axis=1, keepdims=True), 1)
        centroid = (sel[:, :, None] * world.gd_xy_K2[None]).sum(axis=1) / cnt
        return np.where(serving, _heading_to(st.q_B2, centroid), duty)


@dataclass
class _Seeded:
    """A random part: its generator is the named stream `stream_name` of `reset(seed)`."""

    stream_name: ClassVar[str]
    seed: int = 0
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.reset(self.seed)

    def reset(self, seed: int) -> None:
        self.seed = int(seed)
        self._rng = stream(self.seed, self.stream_name)


@dataclass
class RandomHeading(_Seeded):
    """Uniform headings in [−π, π] from the named stream `random_heading` of `reset(seed)`."""

    stream_name: ClassVar[str] = "random_heading"

    def heading(self, world: World, st: BatchState, *, explore: bool) -> np.ndarray:
        return self._rng.uniform(-np.pi, np.pi, size=st.batch)


# -- routers --------------------------------------------------------------------------------


@dataclass
class GreedyEntropyRouter:
    """GI's router: scores = local entropies of the current period's samples (top-U offload)."""

    def scores(self, world: World, st: BatchState, *, explore: bool) -> np.ndarray:
        return current_entropies(world, st)


@dataclass
class RandomRouter(_Seeded):
    """Uniform random scores (a random U-subset) from the stream `random_router` of `reset(seed)`."""

    stream_name: ClassVar[str] = "random_router"

    def scores(self, world: World, st: BatchState, *, explore: bool) -> np.ndarray:
        return self._rng.uniform(0.0, 1.0, size=(st.batch, world.num_gds))


# -- experts --------------------------------------------------------------------------------


@dataclass
class MaxFeasibleRatio:
    """GI's experts: each GD takes the largest ω its *current* rate supports over the window,
    i.e. the largest ω with ω·D ≤ r_k[now]·(window slots)·Δt — greedy: it assumes the rate stays
    as it is now, so a trajectory that moves away makes the upload fail."""

    def ratio_indices(self, world: World, st: BatchState, selected_BK: np.ndarray, *, explore: bool) -> np.ndarray:
        cfg = world.cfg
        period = world.schedule.period_of(st.slot)
        w = len(world.schedule.window_slots(period))
        shadow = None if st.shadow_db_BNK is None else st.shadow_db_BNK[:, st.slot]
        r_BK = rates(st.q_B2, world.gd_xy_K2, cfg.flight.altitude_m, cfg.channel, shadow)
        cap = window_capacity(np.repeat(r_BK[:, None, :], w, axis=1), np.ones(w, dtype=bool), cfg.flight.slot_s)
        return max_feasible_ratio_index(cap, world.ratios_W, cfg.offload.payload_bits)


@dataclass
class FixedRatio:
    """Every GD takes ratio index `index` into Ω (e.g. the last one: always max ω)."""

    index: int

    def ratio_indices(self, world: World, st: BatchState, selected_BK: np.ndarray, *, explore: bool) -> np.ndarray:
        w = len(world.ratios_W)
        idx = self.index if self.index >= 0 else w + self.index
        if not 0 <= idx < w:
            raise ValueError(f"FixedRatio.index: {self.index} is not an index into Ω of size {w}")
        return np.full((st.batch, world.num_gds), idx, dtype=np.int64)


@dataclass
class LocalOnly:
    """ω = 0 for every GD: nobody offloads (the local-inference floor)."""

    def ratio_indices(self, world: World, st: BatchState, selected_BK: np.ndarray, *, explore: bool) -> np.ndarray:
        return np.zeros((st.batch, world.num_gds), dtype=np.int64)


@dataclass
class RandomExperts(_Seeded):
    """Uniform ratio indices in [0, |Ω|) from the stream `random_experts` of `reset(seed)`."""

    stream_name: ClassVar[str] = "random_experts"

    def ratio_indices(self, world: World, st: BatchState, selected_BK: np.ndarray, *, explore: bool) -> np.ndarray:
        return self._rng.integers(0, len(world.ratios_W), size=(st.batch, world.num_gds), dtype=np.int64)


# -- the genie ------------------------------------------------------------------------------


class _FlownByHeadingPart:
    """A whole team whose flight is its `heading_part`'s (reset passed on, if it has one)."""

    heading_part: HeadingPart

    def reset(self, seed: int) -> None:
        reset = getattr(self.heading_part, "reset", None)
        if reset is not None:
            reset(seed)

    def heading(self, world: World, st: BatchState, *, explore: bool) -> np.ndarray:
        return self.heading_part.heading(world, st, explore=explore)


@dataclass
class GenieTeam(_FlownByHeadingPart):
    """Knows the labels. Each period it picks the ≤ U GDs and ratios that maximise the number of
    correct answers, ties broken by the lower total cross-entropy; a GD whose best upload is no
    better than its local answer does not offload.

    Per GD, the best option is the lexicographic max of (correct, −CE) over the allowed ratios
    ω > 0; its gain over the local answer is (Δcorrect, −ΔCE). The objective is a sum over GDs,
    so taking the (at most U) largest gains that are lexicographically > 0 is optimal; equal
    gains go to the lower GD index, equal options to the smaller ratio.

    `capacity_BPK` (bits per episode, period, GD; see `trajectory_capacity`) restricts the
    ratios to those whose payload ω·D fits: the genie on a given path. Without it the channel is
    ignored — the decisions are then an upper bound for every policy only if the uploads are
    also taken to succeed (evaluation runs it in a world whose payload is negligible). It flies
    `heading_part` (default: the reference path)."""

    heading_part: HeadingPart = field(default_factory=ReferenceFollower)
    capacity_BPK: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.capacity_BPK is not None:
            cap = np.asarray(self.capacity_BPK, dtype=np.float64)
            if cap.ndim != 3 or np.any(np.isnan(cap)):
                raise ValueError(f"GenieTeam.capacity_BPK: expected a (B, P, K) array without NaN, got {cap.shape}")
            self.capacity_BPK = cap

    def allowed_ratios(self, world: World, st: BatchState) -> np.ndarray:
        """(B, K) largest ratio index the genie may use this period (|Ω| − 1 when unrestricted)."""
        b, k = st.batch, world.num_gds
        if self.capacity_BPK is None:
            return np.full((b, k), len(world.ratios_W) - 1, dtype=np.int64)
        period = world.schedule.period_of(st.slot)
        cap = self.capacity_BPK
        if cap.shape[0] != b or cap.shape[2] != k or cap.shape[1] <= period:
            raise ValueError(
                f"GenieTeam.capacity_BPK: shape {cap.shape} does not cover batch {b}, period {period}, K = {k}"
            )
        return max_feasible_ratio_index(cap[:, period], world.ratios_W, world.cfg.offload.payload_bits)

    def decide(self, world: World, st: BatchState, *, explore: bool) -> tuple[np.ndarray, np.ndarray]:
        period = world.schedule.period_of(st.slot)
        samples_BK = st.samples_BPK[:, period, :]
        correct_BKO = world.outcomes.correct_SO[samples_BK].astype(np.int64)
        ce_BKO = world.outcomes.ce_SO[samples_BK]
        n_opt = correct_BKO.shape[-1]
        allowed = np.arange(n_opt)[None, None, :] <= self.allowed_ratios(world, st)[..., None]
        allowed[..., 0] = False  # the uploads only; local is the fallback
        # Lexicographic best upload per GD: most correct, then lowest CE, then smallest ratio.
        key = np.where(allowed, correct_BKO * 1.0, -np.inf)
        best_c = key.max(axis=-1, keepdims=True)
        ce_masked = np.where(allowed & (key == best_c), ce_BKO, np.inf)
        best_i = np.argmin(ce_masked, axis=-1)  # argmin takes the first = smallest ratio on ties
        has = np.isfinite(best_c[..., 0])
        gain_c = np.where(has, np.take_along_axis(correct_BKO, best_i[..., None], -1)[..., 0] - correct_BKO[..., 0], 0)
        best_ce = np.take_along_axis(ce_BKO, best_i[..., None], -1)[..., 0]
        gain_e = np.where(has, ce_BKO[..., 0] - best_ce, 0.0)
        positive = has & ((gain_c > 0) | ((gain_c == 0) & (gain_e > 0)))
        b, k = samples_BK.shape
        u = world.cfg.offload.max_offload
        selected = np.zeros((b, k), dtype=bool)
        gdx = np.arange(k)
        for e in range(b):
            # lexsort: last key is primary -> (−gain_c, −gain_e, index) ascending.
            order = np.lexsort((gdx, -gain_e[e], -gain_c[e]))
            picks = [j for j in order if positive[e, j]][:u]
            selected[e, picks] = True
        return selected, np.where(selected, best_i, 0).astype(np.int64)


# -- label-free foresight ---------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ExpectedGain:
    """E[correct(option) − correct(local) | local entropy in bin] per option (option 0 = local,
    gain 0), fitted on one split's samples. Bins are entropy quantiles of the fitting split
    (`bins` of them, ties merged), so each holds about the same number of samples."""

    edges: np.ndarray
    """Inner bin edges (nats), increasing; bin i holds entropies in [edges[i-1], edges[i])."""
    gain_BO: np.ndarray
    """(bins, |Ω|) expected gain of each option per bin; column 0 is 0."""

    @classmethod
    def fit(cls, outcomes: Outcomes, bins: int = 20) -> ExpectedGain:
        if bins < 1:
            raise ValueError(f"ExpectedGain.fit: need >= 1 entropy bin, got {bins}")
        t = outcomes.entropy_S
        edges = entropy_bins(t, bins)
        b_S = np.searchsorted(edges, t, side="right")
        c = outcomes.correct_SO.astype(np.float64)
        gain_SO = c - c[:, :1]
        nb = len(edges) + 1
        sums = np.zeros((nb, c.shape[1]))
        np.add.at(sums, b_S, gain_SO)
        counts = np.bincount(b_S, minlength=nb).astype(np.float64)
        return cls(edges=edges, gain_BO=sums / np.maximum(counts, 1.0)[:, None])

    def gains(self, entropy: np.ndarray) -> np.ndarray:
        """(..., |Ω|) expected gain of every option for samples with these local entropies."""
        return self.gain_BO[np.searchsorted(self.edges, entropy, side="right")]

    def best(self, entropy: np.ndarray, allowed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(gain, ratio index) of the best upload with index ≤ `allowed` (same shape as
        `entropy`); ties go to the smaller ratio; (−inf, 0) where no ratio > 0 is allowed."""
        g = self.gains(entropy)
        n_opt = g.shape[-1]
        ok = np.arange(n_opt) <= np.asarray(allowed)[..., None]
        ok[..., 0] = False
        g = np.where(ok, g, -np.inf)
        idx = np.argmax(g, axis=-1)
        return np.take_along_axis(g, idx[..., None], -1)[..., 0], np.where(np.isfinite(g).any(-1), idx, 0)


def expected_gain_decision(gain_XK: np.ndarray, u: int) -> np.ndarray:
    """(X, K) bool: the ≤ U GDs with the largest expected gains that are > 0 (ties: lower index)."""
    return top_u(np.where(gain_XK > 0, gain_XK, -1.0), u) & (gain_XK > 0)


@dataclass
class BayesForesightTeam(_FlownByHeadingPart):
    """Sees only the entropies, plus perfect knowledge of the flight's channel: each period it
    scores every GD by the expected gain (`ExpectedGain`) of its best ratio feasible under
    `capacity_BPK` (see `trajectory_capacity`) and uploads the top U with a positive gain. The
    best an entropy-only inference policy can do on that flight, up to the fit of the gains
    (on a real test split it can lose to greedy). It flies `heading_part`."""

    gain: ExpectedGain
    capacity_BPK: np.ndarray
    heading_part: HeadingPart = field(default_factory=ReferenceFollower)

    def __post_init__(self) -> None:
        cap = np.asarray(self.capacity_BPK, dtype=np.float64)
        if cap.ndim != 3 or np.any(np.isnan(cap)):
            raise ValueError(
                f"BayesForesightTeam.capacity_BPK: expected a (B, P, K) array without NaN, got {cap.shape}"
            )
        self.capacity_BPK = cap

    def decide(self, world: World, st: BatchState, *, explore: bool) -> tuple[np.ndarray, np.ndarray]:
        period = world.schedule.period_of(st.slot)
        cap = self.capacity_BPK
        if cap.shape[0] != st.batch or cap.shape[2] != world.num_gds or cap.shape[1] <= period:
            raise ValueError(
                f"BayesForesightTeam.capacity_BPK: shape {cap.shape} does not cover batch {st.batch}, "
                f"period {period}, K = {world.num_gds}"
            )
        allowed = max_feasible_ratio_index(cap[:, period], world.ratios_W, world.cfg.offload.payload_bits)
        g, idx = self.gain.best(current_entropies(world, st), allowed)
        selected = expected_gain_decision(g, world.cfg.offload.max_offload)
        return selected, np.where(selected, idx, 0).astype(np.int64)
