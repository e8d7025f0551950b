"""Reference points of every evaluation table (DESIGN §6), on the same fixed test episodes.

* `local_only` — the floor: the UAV flies the reference path (`ReferenceFollower`), nobody
  offloads.
* `ceiling` — every GD at the largest ω, every period, with no channel and no U limit.
* `genie` — knows the labels and, each period, picks the ≤ U GDs and ratios that maximise the
  number of correct answers (ties: lower cross-entropy), the channel ignored: an upper bound on
  the accuracy of every policy (any policy's period ends with each GD's answer either local or a
  successful upload, at most U uploads — one of the genie's candidates).
* `genie_reference_path` — the genie restricted to uploads feasible along the reference path
  (window capacity from the rates along the flown follower path).
* `genie_policy_path` — restricted to uploads feasible along a policy's own trajectories.
* `greedy_reference_path` — GI's inference (top-U local entropy, the largest ω the *current*
  rate supports) on the reference path: the label-free baseline of the rows below.
* `bayes_foresight` — label-free: the best an inference policy that sees only the entropies can
  do with perfect knowledge of the flight's channel (`BayesForesightTeam`: expected gain of
  each option per entropy bin, fitted on DRL-train; per period the top-U GDs by expected gain,
  each at its best feasible ratio), on the reference path; `bayes_foresight_policy_path` on a
  policy's own trajectories. Fitted, so on a test split it can lose to greedy; it is never
  above the genie on the same flight (the genie maximises correct answers over the same
  feasible uploads).
* the flight references (`flight_references(...)`, not part of `reference_points`), at a d_max:
  `flight_bound` — an upper bound on bayes_foresight's accuracy on *every* flight within d_max
  (a relaxation, `marl_uav.evaluation.flight_bound`); `best_found_flight` — bayes_foresight on
  the best flight a search finds per episode (`marl_uav.evaluation.trajectory_search`; hindsight
  of the episode, a lower bound on the best flight's value); `best_fixed_flight_bayes` /
  `_greedy` — the one flight of the plain families (`flight_families`) chosen on validation
  episodes, flown on every test episode: causal, so the floor a learned flight should reach.

"Channel ignored" and "no U limit" are realised *inside the simulator*, so every bound goes
through the same `reset/decide/advance` and the same metrics as a policy: the relaxed world is
the scenario with a negligible payload D (every upload fits any window) and, for the ceiling,
U = K. The data streams do not depend on either, so the episodes see the same samples (checked).

What must hold (tested): local_only ≤ any policy's genie bound; genie ≥ every policy and every
bound except the ceiling; genie_*_path ≤ genie; a policy ≤ genie_policy_path (same path, its
successful uploads are feasible there). Not guaranteed: ceiling ≥ genie — max ω is not always
the best answer for a sample (a sample right locally may be wrong at max ω), so the genie can
beat the ceiling on a real table even with only U uploads; it does hold when every sample's
answer at max ω is at least as good as at every other option (e.g. the synthetic table).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from agents.base import ComposedTeam
from agents.heuristics import (
    BayesForesightTeam,
    FixedRatio,
    FlyTo,
    GenieTeam,
    GreedyEntropyRouter,
    LocalOnly,
    MaxFeasibleRatio,
    ReferenceFollower,
    TrajectoryReplay,
    trajectory_capacity,
)
from marl_uav.evaluation.config import EvalConfig
from marl_uav.evaluation.flight_bound import flight_bound
from marl_uav.evaluation.flight_families import Flights, flight_families
from marl_uav.evaluation.metrics import EvalResult, eval_episode_seeds
from marl_uav.evaluation.on_paths import (
    bayes_on_paths,
    fitted_gain,
    genie_on_paths,
    reflown,
    run_team,
)
from marl_uav.evaluation.rollout import rollout
from marl_uav.evaluation.trajectory_search import (
    BATCH_EPISODES,
    SearchConfig,
    expected_gain_of_flights,
    search_flights,
)
from marl_uav.sim import World, reset
from marl_uav.sim.feasibility import episode_shadowing
from marl_uav.sim.geometry import path_deviation
from marl_uav.sim.rng import child_seeds

NEGLIGIBLE_PAYLOAD_BITS = 1e-3
"""D of the relaxed world: any window (rate ≥ ~1 Mbit/s anywhere in reach) carries it."""

BOUNDS = (
    "local_only",
    "ceiling",
    "genie",
    "genie_reference_path",
    "genie_policy_path",
    "greedy_reference_path",
    "bayes_foresight",
    "bayes_foresight_policy_path",
)


def relaxed_world(world: World, *, no_u_limit: bool = False) -> World:
    """`world` with the channel made irrelevant (payload negligible) and optionally U = K."""
    cfg = world.cfg
    offload = dataclasses.replace(
        cfg.offload,
        payload_bits=NEGLIGIBLE_PAYLOAD_BITS,
        max_offload=cfg.num_gds if no_u_limit else cfg.offload.max_offload,
    )
    return World.build(dataclasses.replace(cfg, offload=offload), table=world.table, split=world.split)


def _check_relaxed(name: str, real: World, relaxed: World, res: EvalResult) -> None:
    ro = res.rollout
    if np.any(ro.offloaded_BPK & ~ro.upload_ok_BPK):
        raise RuntimeError(f"{name}: an upload failed in the relaxed world (payload {NEGLIGIBLE_PAYLOAD_BITS} bits)")
    if not np.array_equal(reset(real, ro.seeds[:1]).samples_BPK, ro.samples_BPK[:1]):
        raise RuntimeError(f"{name}: the relaxed world draws other samples than the scenario")


def reference_points(
    world: World,
    *,
    episodes: int = EvalConfig.episodes,
    seed: int = EvalConfig.seed,
    policy_trajectories: np.ndarray | None = None,
    wall_s: dict[str, float] | None = None,
    on_row: Callable[[str], None] | None = None,
) -> dict[str, EvalResult]:
    """The bounds on the fixed episodes `eval_episode_seeds(seed, episodes)` (see the module docstring).

    `policy_trajectories` (B = episodes, N, 2): a policy's flown paths on the same episodes (its
    `EvalResult.trajectories_BN2`), for `genie_policy_path` and `bayes_foresight_policy_path`.
    `wall_s`, if given, receives each row's wall time (s); `on_row(name)` is called as each row
    is finished (progress)."""
    seeds = eval_episode_seeds(seed, episodes)
    out: dict[str, EvalResult] = {}
    times: dict[str, float] = {} if wall_s is None else wall_s
    clock = time.perf_counter

    def timed(name: str, fn: Callable[[], EvalResult]) -> None:
        t0 = clock()
        out[name] = fn()
        times[name] = clock() - t0
        if on_row is not None:
            on_row(name)

    timed(
        "local_only",
        lambda: run_team(world, ComposedTeam(ReferenceFollower(), GreedyEntropyRouter(), LocalOnly()), seeds, seed),
    )

    def ceiling() -> EvalResult:
        ceiling_world = relaxed_world(world, no_u_limit=True)
        res = run_team(
            ceiling_world, ComposedTeam(ReferenceFollower(), GreedyEntropyRouter(), FixedRatio(-1)), seeds, seed
        )
        _check_relaxed("ceiling", world, ceiling_world, res)
        return res

    def genie() -> EvalResult:
        genie_world = relaxed_world(world)
        res = run_team(genie_world, GenieTeam(), seeds, seed)
        _check_relaxed("genie", world, genie_world, res)
        return res

    timed("ceiling", ceiling)
    timed("genie", genie)
    ref_path = out["local_only"].trajectories_BN2
    ref_cap = trajectory_capacity(world, ref_path, episode_shadowing(world, seeds))
    timed(
        "genie_reference_path",
        lambda: run_team(world, GenieTeam(heading_part=ReferenceFollower(), capacity_BPK=ref_cap), seeds, seed),
    )
    timed(
        "greedy_reference_path",
        lambda: run_team(
            world, ComposedTeam(ReferenceFollower(), GreedyEntropyRouter(), MaxFeasibleRatio()), seeds, seed
        ),
    )
    gain = fitted_gain(world)
    timed("bayes_foresight", lambda: run_team(world, BayesForesightTeam(gain, ref_cap), seeds, seed))
    if policy_trajectories is not None:
        timed("genie_policy_path", lambda: genie_on_paths(world, policy_trajectories, seeds, seed))
        timed("bayes_foresight_policy_path", lambda: bayes_on_paths(world, policy_trajectories, seeds, seed, gain))
    return out


FIXED_FLIGHT_SPLIT = "val"
"""The split the best fixed flight is chosen on (the test split is never read to choose it)."""
FIXED_FLIGHT_SEED_STREAM = "fixed_flight_selection"
"""`child_seeds` stream of the validation episodes the best fixed flight is chosen on."""


def _greedy_on_paths(world: World, trajectories_BN2: np.ndarray, seeds: list[int], seed: int) -> EvalResult:
    """GI's inference (`greedy_reference_path`'s parts) on given flights, re-flown."""
    team = ComposedTeam(
        TrajectoryReplay(reflown(world, trajectories_BN2, seeds)), GreedyEntropyRouter(), MaxFeasibleRatio()
    )
    return run_team(world, team, seeds, seed)


def _mean_accuracy_of(
    world: World, flights_XN2: np.ndarray, seeds: list[int], seed: int, score: Callable[..., EvalResult]
) -> np.ndarray:
    """(X,) mean accuracy over `seeds` of each flight (the same flight on every episode)."""
    e = len(seeds)
    per = max(1, BATCH_EPISODES // e)
    out = []
    for i in range(0, len(flights_XN2), per):
        chunk = flights_XN2[i : i + per]
        res = score(world, np.repeat(chunk, e, axis=0), seeds * len(chunk), seed)
        out.append(res.accuracy_B.reshape(len(chunk), e).mean(axis=1))
    return np.concatenate(out)


def flight_references(
    world: World,
    *,
    d_max_m: float | None = None,
    episodes: int = EvalConfig.episodes,
    seed: int = EvalConfig.seed,
    search: SearchConfig | None = None,
    flights: Flights | None = None,
    wall_s: dict[str, float] | None = None,
) -> dict[str, Any]:
    """The flight references at one d_max (default: the scenario's) on the fixed episodes:

    * `flight_bound` — `flight_bound`'s upper bound on bayes_foresight's accuracy on every
      flight within d_max (a dict of metrics: `accuracy`, `expected_accuracy`, per episode);
    * `best_found_flight` — bayes_foresight on the best flight `search_flights` finds per
      episode (hindsight of the episode; a lower bound on the best flight's value);
    * `best_fixed_flight_bayes`, `best_fixed_flight_greedy` — one flight of the families for
      every episode, chosen on the validation split's episodes (`FIXED_FLIGHT_SPLIT`, seeds
      from `FIXED_FLIGHT_SEED_STREAM`) by bayes_foresight's / greedy's mean accuracy there, then
      evaluated on the test episodes: causal, a flight a policy can fly.

    Also `families` (per family, the per-episode best accuracy, E,), `expected_accuracy` (per
    bayes_foresight row, its label-free objective: local accuracy + expected gain; the bound's is
    the relaxation's), `fixed_flight_names` and `seed_flights` (how many family flights are
    within d_max). `wall_s` gets each row's time."""
    d_max = world.cfg.reward.d_max_m if d_max_m is None else float(d_max_m)
    if not d_max > 0:
        raise ValueError(f"flight_references: d_max must be > 0 m, got {d_max}")
    times: dict[str, float] = {} if wall_s is None else wall_s
    clock = time.perf_counter
    seeds = eval_episode_seeds(seed, episodes)
    gain = fitted_gain(world)
    t0 = clock()
    fam = flights or flight_families(world)
    times["families"] = clock() - t0

    t0 = clock()
    st = reset(world, seeds)
    fb = flight_bound(world, gain, st.samples_BPK, d_max, st.shadow_db_BNK)
    times["flight_bound"] = clock() - t0

    t0 = clock()
    found = search_flights(world, gain, seeds, seed, fam, d_max, search)
    best_found = bayes_on_paths(world, found.traj_EN2, seeds, seed, gain)
    times["best_found_flight"] = clock() - t0

    feasible = np.flatnonzero(path_deviation(fam.traj_XN2, world.ref_xy_N2) <= d_max)
    val_world = World.build(world.cfg, table=world.table, split=FIXED_FLIGHT_SPLIT)
    val_seeds = child_seeds(seed, FIXED_FLIGHT_SEED_STREAM, episodes)
    out: dict[str, Any] = {}
    names: dict[str, str] = {}

    def bayes_score(w: World, t: np.ndarray, s: list[int], sd: int) -> EvalResult:
        return bayes_on_paths(w, t, s, sd, gain)  # gains fitted on drl_train: the same on either split

    scores: dict[str, Callable[..., EvalResult]] = {
        "best_fixed_flight_bayes": bayes_score,
        "best_fixed_flight_greedy": _greedy_on_paths,
    }
    for row, fn in scores.items():
        t0 = clock()
        pick = int(feasible[np.argmax(_mean_accuracy_of(val_world, fam.traj_XN2[feasible], val_seeds, seed, fn))])
        names[row] = fam.names[pick]
        out[row] = fn(world, np.repeat(fam.traj_XN2[pick : pick + 1], episodes, axis=0), seeds, seed)
        times[row] = clock() - t0
    families = {f: v for f in ("reference", "probe", "hover", "tour") if (v := found.family_best(fam, f)) is not None}
    # bayes_foresight's own (label-free) objective on each bayes row: local + expected gain
    entropy = world.outcomes.entropy_S[st.samples_BPK]

    def expected(traj: np.ndarray) -> float:
        eg = expected_gain_of_flights(world, gain, entropy, traj, st.shadow_db_BNK)
        return float(np.mean((fb.local_correct_E + eg) / fb.tasks))

    expected_accuracy = {
        "flight_bound": float(fb.expected_accuracy_E.mean()),
        "best_found_flight": expected(found.traj_EN2),
        "best_fixed_flight_bayes": expected(out["best_fixed_flight_bayes"].trajectories_BN2),
        "bayes_foresight": expected(np.repeat(fam.traj_XN2[:1], episodes, axis=0)),
    }
    bound = {
        "accuracy": float(fb.accuracy_E.mean()),
        "expected_accuracy": float(fb.expected_accuracy_E.mean()),
        "accuracy_B": fb.accuracy_E,
        "d_max_m": d_max,
    }
    return {
        "flight_bound": bound,
        "best_found_flight": best_found,
        **out,
        "families": families,
        "expected_accuracy": expected_accuracy,
        "search_accuracy_E": found.accuracy_E,
        "fixed_flight_names": names,
        "seed_flights": int(len(feasible)),
        "d_max_m": d_max,
    }


def headroom(accuracy: float, local_accuracy: float, genie_accuracy: float) -> float | None:
    """Headroom captured = (acc − local) / (genie − local); None when the genie gains nothing."""
    gap = genie_accuracy - local_accuracy
    if gap <= 0:
        return None
    return (accuracy - local_accuracy) / gap


def with_headroom(metrics: dict[str, Any], bounds: dict[str, EvalResult]) -> dict[str, Any]:
    """A copy of `metrics` with `headroom` from the bounds' local-only and genie accuracies."""
    out = dict(metrics)
    out["headroom"] = headroom(
        metrics["accuracy"], bounds["local_only"].metrics["accuracy"], bounds["genie"].metrics["accuracy"]
    )
    return out


def service_deviations(world: World) -> list[dict[str, float]]:
    """Per GD: d_dev of a probe flight that flies straight to the GD, circles over it and comes
    home (the return rule), and its closest horizontal approach (m). If every GD can be served
    with d_dev well below d_max, the requirement never binds (DESIGN §2 asks to report this)."""
    out = []
    for k, xy in enumerate(world.gd_xy_K2):
        team = ComposedTeam(FlyTo((float(xy[0]), float(xy[1]))), GreedyEntropyRouter(), LocalOnly())
        ro = rollout(world, team, [0])
        d_dev = float(path_deviation(ro.traj_BN2, world.ref_xy_N2)[0])
        closest = float(np.min(np.linalg.norm(ro.traj_BN2[0] - xy, axis=1)))
        out.append({"gd": k, "x_m": float(xy[0]), "y_m": float(xy[1]), "d_dev_m": d_dev, "closest_m": closest})
    return out
