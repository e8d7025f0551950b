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
from typing import Any

import numpy as np

from agents.base import ComposedTeam, TeamPolicy
from agents.heuristics import (
    FixedRatio,
    FlyTo,
    GenieTeam,
    GreedyEntropyRouter,
    LocalOnly,
    ReferenceFollower,
    TrajectoryReplay,
    trajectory_capacity,
)
from marl_uav.evaluation.config import EvalConfig
from marl_uav.evaluation.metrics import EvalResult, episode_seeds
from marl_uav.evaluation.rollout import rollout
from marl_uav.sim import World
from marl_uav.sim.geometry import path_deviation

NEGLIGIBLE_PAYLOAD_BITS = 1e-3
"""D of the relaxed world: any window (rate ≥ ~1 Mbit/s anywhere in reach) carries it."""

BOUNDS = ("local_only", "ceiling", "genie", "genie_reference_path", "genie_policy_path")


def relaxed_world(world: World, *, no_u_limit: bool = False) -> World:
    """`world` with the channel made irrelevant (payload negligible) and optionally U = K."""
    cfg = world.cfg
    offload = dataclasses.replace(
        cfg.offload,
        payload_bits=NEGLIGIBLE_PAYLOAD_BITS,
        max_offload=cfg.num_gds if no_u_limit else cfg.offload.max_offload,
    )
    return World.build(dataclasses.replace(cfg, offload=offload), table=world.table, split=world.split)


def _run(world: World, team: TeamPolicy, seeds: list[int], seed: int) -> EvalResult:
    team.reset(seed)
    return EvalResult.from_rollout(world, rollout(world, team, seeds, explore=False))


def _check_relaxed(name: str, real: World, relaxed: World, res: EvalResult) -> None:
    ro = res.rollout
    if np.any(ro.offloaded_BPK & ~ro.upload_ok_BPK):
        raise RuntimeError(f"{name}: an upload failed in the relaxed world (payload {NEGLIGIBLE_PAYLOAD_BITS} bits)")
    from marl_uav.sim import reset

    if not np.array_equal(reset(real, ro.seeds[:1]).samples_BPK, ro.samples_BPK[:1]):
        raise RuntimeError(f"{name}: the relaxed world draws other samples than the scenario")


def genie_on_paths(world: World, trajectories_BN2: np.ndarray, seeds: list[int], seed: int) -> EvalResult:
    """The genie restricted to uploads feasible along `trajectories_BN2` (one per episode seed).

    The paths are re-flown with `TrajectoryReplay`; capacities are taken from the re-flown path
    (identical up to rounding), so every upload the genie picks succeeds in the sim."""
    traj = np.asarray(trajectories_BN2, dtype=np.float64)
    if traj.shape[0] != len(seeds):
        raise ValueError(f"policy_trajectories: {traj.shape[0]} trajectories for {len(seeds)} episodes")
    flown = rollout(world, ComposedTeam(TrajectoryReplay(traj), GreedyEntropyRouter(), LocalOnly()), seeds).traj_BN2
    genie = GenieTeam(heading_part=TrajectoryReplay(flown), capacity_BPK=trajectory_capacity(world, flown))
    return _run(world, genie, seeds, seed)


def reference_points(
    world: World,
    *,
    episodes: int = EvalConfig.episodes,
    seed: int = EvalConfig.seed,
    policy_trajectories: np.ndarray | None = None,
) -> dict[str, EvalResult]:
    """The bounds on the fixed episodes `episode_seeds(seed, episodes)` (see the module docstring).

    `policy_trajectories` (B = episodes, N, 2): a policy's flown paths on the same episodes (its
    `EvalResult.trajectories_BN2`), for `genie_policy_path`."""
    seeds = episode_seeds(seed, episodes)
    out: dict[str, EvalResult] = {}
    out["local_only"] = _run(world, ComposedTeam(ReferenceFollower(), GreedyEntropyRouter(), LocalOnly()), seeds, seed)

    ceiling_world = relaxed_world(world, no_u_limit=True)
    ceiling = ComposedTeam(ReferenceFollower(), GreedyEntropyRouter(), FixedRatio(-1))
    out["ceiling"] = _run(ceiling_world, ceiling, seeds, seed)
    _check_relaxed("ceiling", world, ceiling_world, out["ceiling"])

    genie_world = relaxed_world(world)
    out["genie"] = _run(genie_world, GenieTeam(), seeds, seed)
    _check_relaxed("genie", world, genie_world, out["genie"])

    ref_path = out["local_only"].trajectories_BN2
    ref_genie = GenieTeam(heading_part=ReferenceFollower(), capacity_BPK=trajectory_capacity(world, ref_path))
    out["genie_reference_path"] = _run(world, ref_genie, seeds, seed)
    if policy_trajectories is not None:
        out["genie_policy_path"] = genie_on_paths(world, policy_trajectories, seeds, seed)
    return out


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
