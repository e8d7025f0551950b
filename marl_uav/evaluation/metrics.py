"""Evaluation metrics (DESIGN §6) and `evaluate_team`: fixed test episodes through the batched sim.

Definitions (a *task* is one GD's sample in one period; every period, also one cut short by the
mission end, gives each GD one task):

* `accuracy` — correct answers / tasks; `accuracy_per_gd` the same per GD.
* `offload_share_per_gd` — attempts / tasks per GD; an *attempt* is a selected GD with ω > 0.
* `offload_success_ratio_per_gd` — successful uploads / attempts per GD, **None** (JSON null)
  for a GD that never attempted (a ratio of 0/0 is not a number; NaN would break JSON and
  means). `offload_success_ratio_mean` averages the GDs that attempted (None if none did);
  `offload_success_ratio` pools all attempts.
* `offload_ratio_mean_per_gd` — mean ω over a GD's attempts (None without attempts).
* `d_dev_*` — d_dev(Q) = sqrt(mean_n ‖q[n] − q_ref[n]‖²) per episode (m): mean, max, std;
  `constraint_satisfied_share` = share of episodes with d_dev ≤ d_max (`d_max_m`).
* `greedy_agreement` — share of attempts whose GD is among its period's top-U local entropies
  (label-free: how closely a router follows greedy-entropy); `served_distance_m` — mean
  horizontal UAV–GD distance over the window slots of each attempt, `served_distance_ref_m` the
  same from the reference checkpoints (does the flight come closer to whom it serves?).
* `reward_mean` / `reward_std` — the episode return Σ_n r[n] over episodes, and its two terms
  `reward_inference_mean`, `reward_deviation_mean`; `cross_entropy_mean` — CE per task.

Metrics live only here; the physics (successes, correctness, CE, rewards) is the sim's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.base import TeamPolicy
from marl_uav.config import ScenarioConfig
from marl_uav.evaluation.config import EvalConfig
from marl_uav.evaluation.rollout import Rollout, rollout
from marl_uav.logits.table import LogitTable
from marl_uav.sim import World
from marl_uav.sim.feasibility import capacity_from_rates
from marl_uav.sim.geometry import path_deviation
from marl_uav.sim.offload import max_feasible_ratio_index
from marl_uav.sim.rng import child_seeds

EPISODE_SEED_STREAM = "eval_episodes"
"""Name of the `child_seeds` stream the evaluation episode seeds come from."""

REQUIRED_METRICS = (
    "accuracy",
    "accuracy_per_gd",
    "offload_success_ratio_per_gd",
    "offload_share_per_gd",
    "d_dev_mean",
    "d_dev_max",
    "constraint_satisfied_share",
    "reward_mean",
    "cross_entropy_mean",
)


def eval_episode_seeds(seed: int, episodes: int) -> list[int]:
    """The fixed evaluation episode seeds: the same list for every method and bound."""
    if episodes < 1:
        raise ValueError(f"episodes: must be >= 1, got {episodes}")
    return child_seeds(seed, EPISODE_SEED_STREAM, episodes)


def evaluation_world(scenario: ScenarioConfig, eval_cfg: EvalConfig, table: LogitTable | None = None) -> World:
    """The World of the test episodes: the scenario on `eval_cfg.split`."""
    return World.build(scenario, table=table, split=eval_cfg.split)


def _ratio_or_none(num: np.ndarray, den: np.ndarray) -> list[float | None]:
    return [float(a) / float(b) if b > 0 else None for a, b in zip(num, den)]


def _mean_or_none(values: list[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def served_distances(world: World, traj_BN2: np.ndarray, attempt_BPK: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B,) mean horizontal distance UAV–GD over the window slots of each attempt, for the flown
    trajectory and for the reference checkpoints (NaN for an episode without attempts)."""
    sch = world.schedule
    b = traj_BN2.shape[0]
    tot, tot_ref, cnt = np.zeros(b), np.zeros(b), np.zeros(b)
    for period in range(sch.num_periods):
        slots = list(sch.window_slots(period))
        att = attempt_BPK[:, period]
        if not slots or not att.any():
            continue
        d = np.linalg.norm(traj_BN2[:, slots, None, :] - world.gd_xy_K2[None, None], axis=-1).mean(axis=1)
        d_ref = np.linalg.norm(world.ref_xy_N2[slots, None, :] - world.gd_xy_K2[None], axis=-1).mean(axis=0)
        tot += (d * att).sum(axis=1)
        tot_ref += (d_ref[None] * att).sum(axis=1)
        cnt += att.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return tot / cnt, tot_ref / cnt


def agreement(attempts_BPK: np.ndarray, other_BPK: np.ndarray) -> float | None:
    """Share of the attempts (True entries of `attempts_BPK`) that `other_BPK` makes too; None
    without attempts."""
    att = int(attempts_BPK.sum())
    return float((attempts_BPK & other_BPK).sum()) / att if att else None


def ratio_vs_fit(world: World, ro: Rollout) -> dict[str, float | None]:
    """Shares of `ro`'s upload attempts whose ratio is below / at / above the largest ratio the
    window of the flight flown carried (`max_feasible_ratio_index` of the window capacity of the
    rates the sim delivered, `ro.rate_BNK`): `below_fit` a larger upload would have succeeded,
    `above_fit` the upload failed. None each without attempts."""
    cap_BPK = capacity_from_rates(world, ro.rate_BNK)
    att = ro.offloaded_BPK
    fit = max_feasible_ratio_index(cap_BPK, world.ratios_W, world.cfg.offload.payload_bits)[att]
    chosen = np.searchsorted(world.ratios_W, ro.ratio_BPK[att])
    shares = {"below_fit": chosen < fit, "at_fit": chosen == fit, "above_fit": chosen > fit}
    return {name: (float(m.mean()) if len(chosen) else None) for name, m in shares.items()}


def greedy_agreement(world: World, ro: Rollout) -> float | None:
    """Share of upload attempts whose GD is among its period's top-U local entropies (what the
    greedy-entropy router would pick); None without attempts. Label-free."""
    ent = world.outcomes.entropy_S[ro.samples_BPK]
    u = world.cfg.offload.max_offload
    top = np.argsort(-ent, axis=2, kind="stable")[:, :, :u]
    greedy = np.zeros(ent.shape, dtype=bool)
    np.put_along_axis(greedy, top, True, axis=2)
    return agreement(ro.offloaded_BPK, greedy)


def compute_metrics(world: World, ro: Rollout) -> dict[str, Any]:
    """The JSON-ready metrics of a rollout (see the module docstring for definitions)."""
    b, p, k = ro.correct_BPK.shape
    tasks_per_gd = b * p
    attempts_K = ro.offloaded_BPK.sum(axis=(0, 1))
    ok_K = ro.upload_ok_BPK.sum(axis=(0, 1))
    ratio_sum_K = np.where(ro.offloaded_BPK, ro.ratio_BPK, 0.0).sum(axis=(0, 1))
    d_dev_B = path_deviation(ro.traj_BN2, world.ref_xy_N2)
    d_max = world.cfg.reward.d_max_m
    ret_B = ro.reward_BN.sum(axis=1)
    success_per_gd = _ratio_or_none(ok_K, attempts_K)
    total_attempts = int(attempts_K.sum())
    served, served_ref = served_distances(world, ro.traj_BN2, ro.offloaded_BPK)
    pooled = np.isfinite(served)
    return {
        "episodes": int(b),
        "periods": int(p),
        "num_gds": int(k),
        "accuracy": float(ro.correct_BPK.mean()),
        "accuracy_std_episodes": float(ro.correct_BPK.mean(axis=(1, 2)).std()),
        "accuracy_per_gd": [float(x) for x in ro.correct_BPK.mean(axis=(0, 1))],
        "offload_attempts_per_gd": [int(x) for x in attempts_K],
        "offload_successes_per_gd": [int(x) for x in ok_K],
        "offload_success_ratio_per_gd": success_per_gd,
        "offload_success_ratio_mean": _mean_or_none(success_per_gd),
        "offload_success_ratio": float(ok_K.sum()) / total_attempts if total_attempts else None,
        "offload_share_per_gd": [float(x) / tasks_per_gd for x in attempts_K],
        "offload_share": float(total_attempts) / (tasks_per_gd * k),
        "offload_ratio_mean_per_gd": _ratio_or_none(ratio_sum_K, attempts_K),
        "d_dev_mean": float(d_dev_B.mean()),
        "d_dev_max": float(d_dev_B.max()),
        "d_dev_std": float(d_dev_B.std()),
        "d_max_m": float(d_max),
        "constraint_satisfied_share": float(np.mean(d_dev_B <= d_max)),
        "reward_mean": float(ret_B.mean()),
        "reward_std": float(ret_B.std()),
        "reward_inference_mean": float(ro.reward_inference_BN.sum(axis=1).mean()),
        "reward_deviation_mean": float(ro.reward_deviation_BN.sum(axis=1).mean()),
        "cross_entropy_mean": float(ro.ce_BPK.mean()),
        "return_rule_share": float(ro.returned_BN.any(axis=1).mean()),
        "greedy_agreement": greedy_agreement(world, ro),
        "served_distance_m": float(served[pooled].mean()) if pooled.any() else None,
        "served_distance_ref_m": float(served_ref[pooled].mean()) if pooled.any() else None,
    }


@dataclass(frozen=True, eq=False)
class EvalResult:
    """One team on the fixed test episodes: JSON-ready `metrics`, per-episode arrays, paths."""

    metrics: dict[str, Any]
    trajectories_BN2: np.ndarray
    d_dev_B: np.ndarray
    accuracy_B: np.ndarray
    reward_B: np.ndarray
    episode_seeds: tuple[int, ...]
    rollout: Rollout = field(repr=False)

    @classmethod
    def from_rollout(cls, world: World, ro: Rollout) -> EvalResult:
        return cls(
            metrics=compute_metrics(world, ro),
            trajectories_BN2=ro.traj_BN2,
            d_dev_B=path_deviation(ro.traj_BN2, world.ref_xy_N2),
            accuracy_B=ro.correct_BPK.mean(axis=(1, 2)),
            reward_B=ro.reward_BN.sum(axis=1),
            episode_seeds=ro.seeds,
            rollout=ro,
        )


def evaluate_team(
    world: World,
    team: TeamPolicy,
    *,
    episodes: int = EvalConfig.episodes,
    seed: int = EvalConfig.seed,
    explore: bool = False,
) -> EvalResult:
    """Evaluate `team` on `episodes` fixed episodes (seeds from `eval_episode_seeds(seed, episodes)`,
    the same for every method), all in one batch through the sim. The team is `reset(seed)` first
    (random parts then act the same on every call). Use a test-split world
    (`evaluation_world`)."""
    seeds = eval_episode_seeds(seed, episodes)
    team.reset(seed)
    return EvalResult.from_rollout(world, rollout(world, team, seeds, explore=explore))


def convergence_episode(
    reward: Sequence[float] | np.ndarray, *, window: int = 100, final: int = 500, frac: float = 0.95
) -> int | None:
    """Fig. 5's convergence point of a training-reward curve: the first episode at which the
    `window`-episode moving average of `reward` has covered `frac` of the way from the first
    window's mean to the last `final` episodes' mean; None if the curve is shorter than
    window + final or never rose."""
    r = np.asarray(reward, dtype=float)
    if len(r) < window + final:
        return None
    start, end = float(r[:window].mean()), float(r[-final:].mean())
    if not end > start:
        return None
    ma = np.convolve(r, np.ones(window) / window, mode="valid")  # ma[i] = mean of r[i : i + window]
    hit = np.nonzero(ma >= start + frac * (end - start))[0]
    return int(hit[0] + window - 1) if len(hit) else None
