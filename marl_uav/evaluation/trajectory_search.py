"""The flight search: per episode, the best flight it can find within d_max for `bayes_foresight`.

What it maximises is the episode's accuracy of `BayesForesightTeam` flown on the flight
(`bayes_on_paths`: the sim's own rollout, so the value is exactly what the row reports). It
knows the episode's samples and labels (hindsight, as the genie), so it is the per-episode best
flight for that inference as far as the search reaches: a *lower* bound on the best flight's
value, which `flight_bound` bounds from above.

1. Seeds: every flight of `flight_families` (reference path, per-GD probes, hover grid,
   two-point tours) with d_dev ≤ d_max is scored on every episode; each episode keeps its best.
2. Refinement (`SearchConfig.rounds` > 0): the cross-entropy method over the N − 1 headings,
   centred per episode on that episode's best seed (a candidate of the first round). Flights
   are moved by the sim's `step_positions` (return rule included); a candidate replaces the
   incumbent only if it is feasible and strictly better.

So the result is ≥ every seeded family on every episode by construction (tested).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.heuristics import ExpectedGain, expected_gain_decision
from marl_uav.evaluation.flight_families import Flights
from marl_uav.evaluation.on_paths import bayes_on_paths
from marl_uav.sim.feasibility import period_capacity
from marl_uav.sim.geometry import path_deviation
from marl_uav.sim.mobility import step_positions
from marl_uav.sim.offload import max_feasible_ratio_index
from marl_uav.sim.world import World

BATCH_EPISODES = 8192
"""Episodes per rollout when scoring candidates (memory: the rollout keeps (B, N, K) rates)."""


@dataclass(frozen=True)
class SearchConfig:
    """Cross-entropy refinement settings (plain parameters of the search, not of the scenario)."""

    population: int = 32
    """Candidate flights per episode per round."""
    elites: int = 4
    """Best candidates whose headings refit the sampling distribution."""
    rounds: int = 6
    """Rounds of sample → rank → refit (0: the seeds alone)."""
    init_std: float = 0.3
    """Initial standard deviation of every heading (rad), around the episode's best seed's."""
    smoothing: float = 0.7
    """Weight of the new elite mean/std against the old one."""
    seed: int = 0
    """Seed of the candidate draws."""

    def __post_init__(self) -> None:
        if self.population < 2 or not 1 <= self.elites < self.population:
            raise ValueError(
                f"SearchConfig: need population >= 2 and 1 <= elites < population, got {self.population}, {self.elites}"
            )
        if self.rounds < 0 or self.init_std <= 0 or not 0 < self.smoothing <= 1:
            raise ValueError("SearchConfig: need rounds >= 0, init_std > 0 and smoothing in (0, 1]")


@dataclass(frozen=True, eq=False)
class SearchResult:
    """The best flight found per episode, and what the seeds alone reached."""

    traj_EN2: np.ndarray
    accuracy_E: np.ndarray
    """bayes_foresight's accuracy on the found flight, per episode."""
    seed_accuracy_XE: np.ndarray
    """(X, E) its accuracy on every feasible seed flight (rows: `seed_index`)."""
    seed_index: np.ndarray
    """(X,) indices into the families' flights of the feasible seeds."""

    def family_best(self, flights: Flights, prefix: str) -> np.ndarray | None:
        """(E,) per episode the best feasible flight of one family (None if none is feasible)."""
        rows = np.isin(self.seed_index, flights.family(prefix))
        return self.seed_accuracy_XE[rows].max(axis=0) if rows.any() else None


def fly(world: World, headings_XM: np.ndarray) -> np.ndarray:
    """(X, N, 2) flights from the start under headings (X, N − 1), with the return rule."""
    x, n = headings_XM.shape[0], world.num_slots
    traj = np.empty((x, n, 2))
    q = np.repeat(world.start_2[None], x, axis=0)
    traj[:, 0] = q
    step = world.cfg.flight.step_m
    for s in range(n - 1):
        q, _ = step_positions(q, headings_XM[:, s], s, num_slots=n, step_m=step, end_2=world.end_2)
        traj[:, s + 1] = q
    return traj


def expected_gain_of_flights(
    world: World,
    gain: ExpectedGain,
    entropy_XPK: np.ndarray,
    traj_XN2: np.ndarray,
    shadow_db_XNK: np.ndarray | None = None,
) -> np.ndarray:
    """(X,) expected correct answers gained over local along each flight (BayesForesight's rule)."""
    cap = period_capacity(world, traj_XN2, shadow_db_XNK)
    allowed = max_feasible_ratio_index(cap, world.ratios_W, world.cfg.offload.payload_bits)
    g, _ = gain.best(entropy_XPK, allowed)
    x, p, k = g.shape
    sel = expected_gain_decision(g.reshape(x * p, k), world.cfg.offload.max_offload).reshape(x, p, k)
    return np.where(sel, g, 0.0).sum(axis=(1, 2))


def reference_headings(world: World, ref_traj_N2: np.ndarray) -> np.ndarray:
    """(N − 1,) headings that re-fly a recorded flight of full-length moves."""
    d = np.diff(np.asarray(ref_traj_N2), axis=0)
    return np.arctan2(d[:, 1], d[:, 0])


def score_flights(world: World, gain: ExpectedGain, cand_EMN2: np.ndarray, seeds: list[int], seed: int) -> np.ndarray:
    """(E, M) bayes_foresight's accuracy on M candidate flights per episode (`bayes_on_paths`)."""
    e, m = cand_EMN2.shape[:2]
    flat = cand_EMN2.reshape(e * m, world.num_slots, 2)
    flat_seeds = [s for s in seeds for _ in range(m)]
    out = np.empty(e * m)
    for i in range(0, e * m, BATCH_EPISODES):
        j = min(i + BATCH_EPISODES, e * m)
        out[i:j] = bayes_on_paths(world, flat[i:j], flat_seeds[i:j], seed, gain).accuracy_B
    return out.reshape(e, m)


def search_flights(
    world: World,
    gain: ExpectedGain,
    seeds: list[int],
    seed: int,
    flights: Flights,
    d_max_m: float,
    cfg: SearchConfig | None = None,
) -> SearchResult:
    """Per episode of `seeds`, the best flight found within d_max (module docstring)."""
    cfg = cfg or SearchConfig()
    e = len(seeds)
    feasible = np.flatnonzero(path_deviation(flights.traj_XN2, world.ref_xy_N2) <= d_max_m)
    if len(feasible) == 0:
        raise ValueError(f"search_flights: no seed flight is within d_max = {d_max_m} m (the reference path is not?)")
    seed_traj = flights.traj_XN2[feasible]
    acc_XE = score_flights(world, gain, np.broadcast_to(seed_traj[None], (e, *seed_traj.shape)), seeds, seed).T
    top = np.argmax(acc_XE, axis=0)
    best_traj = seed_traj[top].copy()
    best_val = acc_XE[top, np.arange(e)].copy()
    if cfg.rounds:
        _refine(world, gain, seeds, seed, best_traj, best_val, d_max_m, cfg)
    return SearchResult(traj_EN2=best_traj, accuracy_E=best_val, seed_accuracy_XE=acc_XE, seed_index=feasible)


def _refine(
    world: World,
    gain: ExpectedGain,
    seeds: list[int],
    seed: int,
    best_traj: np.ndarray,
    best_val: np.ndarray,
    d_max_m: float,
    cfg: SearchConfig,
) -> None:
    """The cross-entropy method around each episode's incumbent; updates it in place."""
    e, n = best_traj.shape[0], world.num_slots
    m = cfg.population
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 0x7A1E]))
    mu = np.stack([reference_headings(world, t) for t in best_traj])  # (E, N-1)
    sd = np.full_like(mu, cfg.init_std)
    rows = np.arange(e)
    for _ in range(cfg.rounds):
        theta = mu[:, None, :] + sd[:, None, :] * rng.standard_normal((e, m, n - 1))
        traj = fly(world, theta.reshape(e * m, n - 1)).reshape(e, m, n, 2)
        excess = path_deviation(traj.reshape(e * m, n, 2), world.ref_xy_N2).reshape(e, m) - d_max_m
        val = np.where(excess <= 0, score_flights(world, gain, traj, seeds, seed), -1e9 - excess)
        order = np.argsort(-val, axis=1, kind="stable")
        top = order[:, 0]
        better = (val[rows, top] > best_val) & (excess[rows, top] <= 0)
        best_val[better] = val[rows, top][better]
        best_traj[better] = traj[rows, top][better]
        el = np.take_along_axis(theta, order[:, : cfg.elites, None], axis=1)
        # circular mean and spread of the elite headings
        c, s = np.cos(el).mean(axis=1), np.sin(el).mean(axis=1)
        new_sd = np.sqrt(np.maximum(-2.0 * np.log(np.maximum(np.hypot(c, s), 1e-12)), 1e-6))
        mu = mu + cfg.smoothing * np.angle(np.exp(1j * (np.arctan2(s, c) - mu)))
        sd = cfg.smoothing * new_sd + (1.0 - cfg.smoothing) * sd
