"""The training loop (paper Algorithm 1): collect → store → update → soft-update, per episode.

`train(cfg, out_dir, *, resume=False, progress=True, parts=None) -> Path` writes a run directory
(`parts`: your own part classes for some groups, see `train`):

    config.yaml        the resolved RunConfig (values only; `load_run_config` reads it back)
    log.csv            one row per episode (reward terms, accuracy, d_dev, λ, τ, σ², losses)
    checkpoint.pt      the latest checkpoint (every `train.checkpoint_every` episodes and at the end)
    checkpoint.prev.pt the one before it (the fallback when the latest cannot be read)
    policy.pt          the final actors (what `load_policy` loads)
    metrics.json       training summary (wall time, episodes/s, last-100 means); `marl-uav
                       evaluate` / `run` add the evaluation
    training_curve.png reward / accuracy / d_dev / λ against the episode

The loop reads top to bottom: seeds → world → learner → for each chunk of E episodes: anneal
(τ_ξ, τ_ω, σ²) = κ^e·(…) → collect E episodes (batched sim, or the AEC env) → replay → E
updates → λ dual step (Lagrangian mode) → log → checkpoint. `resume=True` continues from
`checkpoint.pt` (or `checkpoint.prev.pt` if the latest is damaged) and ends bit-identical (CPU)
to an uninterrupted run.

Failure rules (`marl_uav.training.rundir`): everything that can be checked (config, table, the
test split `evaluate` will need, `--out`) is checked before a file is written; a fresh run is
staged beside `--out` and appears there with its first checkpoint, so a failed `train` leaves
nothing behind; a non-finite loss, λ or parameter stops the run (`NonFiniteError`) with its last
good checkpoint intact; on resume `log.csv` is restored from the copy the checkpoint carries.

The loop runs with subnormal floats flushed to zero (`torch.set_flush_denormal`, x86 FTZ/DAZ):
the replay holds Gumbel-softmax relaxations and Adam moments that decay below 1.2e-38, and
subnormal arithmetic slows a long run down as it goes; the trained parameters and every logged
value are bit-identical either way (measured: docs/results/trainer_settings.md).

What acts is the run's team (`train.team`) through `agents.team.build_team`: the learner's
networks for the learned parts, heuristic parts for the others. A team without a learned part
is not trained: the run directory gets its config, an empty policy and a training summary that
says so, and `marl-uav evaluate` evaluates it like any other.
"""

from __future__ import annotations

import csv
import dataclasses
import os
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from agents.heuristics import FlyTo
from agents.learned import ExplorationNoise
from agents.team import TeamParts, build_team
from agents.team_spec import PartRef, with_parts
from marl_uav.evaluation.metrics import evaluation_world
from marl_uav.files import write_json
from marl_uav.hdrl.paths import UpdateStats, path_of
from marl_uav.hdrl.replay import EpisodeBatch, EpisodeReplay
from marl_uav.locks import dir_lock
from marl_uav.machine import machine
from marl_uav.outputs import check_creatable
from marl_uav.schema import ConfigError, dump_yaml, from_dict, to_dict
from marl_uav.sim.rng import stream
from marl_uav.torchio import torch_save_atomic
from marl_uav.training import rundir
from marl_uav.training.build import build_learner
from marl_uav.training.checkpoint import FORMAT_VERSION, CheckpointError, load_latest_checkpoint
from marl_uav.training.collector import EpisodeStats, Exploration, collect_aec, collect_batched
from marl_uav.training.config import RunConfig, upgrade_saved_config
from marl_uav.training.diagnostics import DIAGNOSTIC_KEYS, DiagnosticStates, diagnose
from marl_uav.training.flight_planning import close_due_rounds
from marl_uav.training.limits import check_fits
from marl_uav.training.rundir import CONFIG, LOG, METRICS, POLICY, TENSORBOARD


@dataclasses.dataclass(frozen=True, kw_only=True)
class LogRow:
    """One row of `log.csv` (one training episode). The update columns repeat the last update's
    statistics (`UpdateStats`, NaN before the first), the diagnostic columns the last
    diagnostics (`marl_uav.training.diagnostics`, NaN when off)."""

    episode: int
    reward: float
    """r_inf − λ·dev summed over the episode."""
    reward_inference: float
    reward_deviation: float
    accuracy: float
    d_dev_m: float
    offload_share: float
    upload_ok_share: float
    lambda_: float
    """λ when the episode was collected (column `lambda`)."""
    tau_xi: float
    tau_omega: float
    noise_var: float
    critic_loss: float
    actor_loss: float
    q_mean: float
    td_error: float
    gating_loss: float
    q0_mean: float
    return0_mean: float
    critic_rank_corr: float
    gating_greedy_agreement: float
    gating_logit_spread: float
    offload_share_min: float
    offload_share_max: float
    served_dist_m: float
    served_dist_ref_m: float
    updates: int
    wall_s: float

    @staticmethod
    def columns() -> tuple[str, ...]:
        """The CSV header (the fields, `lambda_` as `lambda`)."""
        return tuple(f.name.rstrip("_") for f in dataclasses.fields(LogRow))

    def as_csv(self) -> dict[str, Any]:
        return {f.name.rstrip("_"): getattr(self, f.name) for f in dataclasses.fields(self)}


LOG_FIELDS = LogRow.columns()
"""`log.csv`'s columns, in order."""
UPDATE_COLUMNS = tuple(f.name for f in dataclasses.fields(UpdateStats) if f.name in LOG_FIELDS)
"""The `UpdateStats` a log row carries (all but `target_mean`)."""
CARRIED_COLUMNS = (*UPDATE_COLUMNS, *DIAGNOSTIC_KEYS)
"""The columns a row repeats from the last update and diagnostics (saved in the checkpoint)."""


def episode_seeds(cfg: RunConfig) -> np.ndarray:
    """Episode seeds (the data stream of each training episode); prefix-stable in `episodes`."""
    return stream(cfg.train.loop.seed, "episodes").integers(0, 2**63 - 1, size=cfg.train.loop.episodes)


FINGERPRINT_EPISODES = 5000
"""The unit of the critic's fingerprint (our update path's): training progress in units
of the paper's 5,000-episode budget, e / 5000 — a constant, not `train.episodes`, so a resumed
run that extends `train.episodes` trains exactly as one longer run."""


def fingerprint_of(episode: float) -> float:
    """The fingerprint of episode e: e / FINGERPRINT_EPISODES."""
    return episode / FINGERPRINT_EPISODES


def with_fingerprint(batch: EpisodeBatch, first_episode: int, cfg: RunConfig) -> EpisodeBatch:
    """The batch stamped with its episodes' fingerprints (`fingerprint_of`) when the critic reads
    them (`UpdatePath.fingerprint`: ours), else unchanged."""
    if not path_of(cfg.train).fingerprint:
        return batch
    fp = (first_episode + np.arange(batch.size, dtype=np.float32)[:, None]) / FINGERPRINT_EPISODES
    return dataclasses.replace(batch, fingerprint_B1=fp)


def _after_chunk(done: int) -> None:
    """Hook run after each collected chunk (tests interrupt a run here to simulate a kill)."""


class _Run:
    """The mutable state of one training run (what a checkpoint holds)."""

    def __init__(self, cfg: RunConfig) -> None:
        t = cfg.train
        self.cfg = cfg
        self.learner, self.world = build_learner(cfg)
        self.actors = build_team(t.team, self.learner.policy)
        self.replay = EpisodeReplay(t.optim.replay_episodes)
        self.explore_rng = stream(t.loop.seed, "explore")
        self.replay_rng = stream(t.loop.seed, "replay")
        self.noise = ExplorationNoise(self.explore_rng)
        self.lam = float(cfg.scenario.reward.deviation_weight)
        self.done = 0
        self.log_values: dict[str, float] = {}
        """The update statistics and diagnostics the next log rows repeat until they are recomputed
        (saved in the checkpoint, so a resumed log equals the uninterrupted one)."""
        self.log_record: str | None = None
        """`log.csv`'s text at the checkpoint (saved in it: resume restores a torn or short log)."""

    def state_dict(self) -> dict[str, Any]:
        return {
            "format_version": FORMAT_VERSION,
            "episode": self.done,
            "lambda": self.lam,
            "config": to_dict(self.cfg),
            "learner": self.learner.state_dict(),
            "replay": self.replay.state_dict(),
            "rng": {"explore": self.explore_rng.bit_generator.state, "replay": self.replay_rng.bit_generator.state},
            "log_values": dict(self.log_values),
            "log": self.log_record,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.done = int(state["episode"])
        self.lam = float(state["lambda"])
        self.learner.load_state_dict(state["learner"])
        self.replay.load_state_dict(state["replay"])
        self.explore_rng.bit_generator.state = state["rng"]["explore"]
        self.replay_rng.bit_generator.state = state["rng"]["replay"]
        # optional: checkpoints written before issue 23 lack it (their resumed rows start at NaN)
        self.log_values = {str(k): float(v) for k, v in dict(state.get("log_values", {})).items()}
        log = state.get("log")  # optional too: older checkpoints carry no copy of the log
        self.log_record = log if isinstance(log, str) else None

    def policy_state(self) -> dict[str, Any]:
        return self.learner.policy.state_dict()


def _check_resumable(saved: dict[str, Any], cfg: RunConfig, path: Path) -> None:
    now = to_dict(cfg)
    try:  # keys added since the checkpoint was written take their defaults (e.g. train.team.router_kwargs)
        saved = to_dict(from_dict(RunConfig, saved))
    except ConfigError:
        pass
    diff = [key for key in _differing_keys(saved, now) if key != "train.loop.episodes"]  # a resume may extend a run
    if diff:
        raise ConfigError(f"--resume: the config differs from the one {path} was trained with ({', '.join(diff)})")


def _differing_keys(a: Any, b: Any, prefix: str = "") -> list[str]:
    """The dotted keys whose values differ between two config dicts (a section absent from one
    differs as a whole)."""
    if not (isinstance(a, dict) and isinstance(b, dict)):
        return [] if a == b else [prefix.rstrip(".") or "sections"]
    return [d for k in {**a, **b} for d in _differing_keys(a.get(k), b.get(k), f"{prefix}{k}.")]


@contextmanager
def flush_denormals() -> Iterator[None]:
    """Flush subnormal floats to zero on the CPU inside the block (torch's default, off, after)."""
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


def train(
    cfg: RunConfig,
    out_dir: str | Path,
    *,
    resume: bool = False,
    progress: bool = True,
    parts: Mapping[str, PartRef] | None = None,
) -> Path:
    """Train the learned parts of `cfg.train.team` on `cfg.scenario`; returns the run directory.

    `parts` drives some groups (`heading`, `router`, `experts`) by your own part classes instead
    of the config's: `train(cfg, out, parts={"router": MyRouter})` or
    `parts={"router": (MyRouter, {"window": 3})}` — the same as `train.team.router:
    pkg.mod:MyRouter` with `router_kwargs` (`agents.team_spec.with_parts`; the run's config.yaml
    records the import path, so `marl-uav evaluate` reloads it)."""
    if parts:
        cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, team=with_parts(cfg.train.team, parts)))
    out = Path(out_dir)
    with dir_lock(out):  # one writer per run directory, taken before any work
        if not cfg.train.team.learns_anything:
            return _untrained(cfg, out, resume=resume)
        set_threads(cfg)
        run = prepare_run(cfg, out, resume=resume)
        return _train_locked(cfg, run, out, progress)


def _train_locked(cfg: RunConfig, run: _Run, out: Path, progress: bool) -> Path:
    with rundir.RunStaging(out) as stage:
        loop = RunLoop(cfg, run, stage, progress)
        with flush_denormals():
            try:
                while not loop.finished:
                    chunk = loop.plan()
                    batch, st = collect_chunk(run, chunk)
                    loop.absorb(chunk, batch, st)
            finally:
                loop.close()
        return loop.finish()


def set_threads(cfg: RunConfig) -> None:
    """torch's intra-op threads as `train.threads` says (0: leave torch's default)."""
    if cfg.train.loop.threads > 0:
        torch.set_num_threads(cfg.train.loop.threads)


def prepare_run(cfg: RunConfig, out: Path, *, resume: bool) -> _Run:
    """A run's state, checked before anything is written: `--out`, the evaluation split, and with
    `resume` the checkpoint (loaded; a damaged latest is replaced by the previous one)."""
    rundir.check_out_dir(out)
    check_fits(cfg)  # refuse a run that cannot fit this machine before allocating it
    run = _Run(cfg)
    _check_evaluable(cfg)
    if rundir.holds_run(out):
        if not resume:
            raise ConfigError(
                f"{out} already holds a training run; pass --resume to continue it or choose another --out"
            )
        state, ckpt_path = load_latest_checkpoint(out)
        _check_resumable(upgrade_saved_config(state["config"], str(ckpt_path)), cfg, ckpt_path)
        try:
            run.load_state_dict(state)
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise CheckpointError(f"checkpoint {ckpt_path}: does not match this run ({exc!r:.160})") from None
        if ckpt_path != out / rundir.CHECKPOINT:  # the latest was damaged: the previous becomes the latest
            os.replace(ckpt_path, out / rundir.CHECKPOINT)
    return run


def _check_evaluable(cfg: RunConfig) -> None:
    """`evaluate` will need the eval split with enough samples for K: fail now, not after training."""
    evaluation_world(cfg.scenario, cfg.eval)


@dataclasses.dataclass(frozen=True)
class Chunk:
    """What one chunk of a run collects: episodes e0 … e0 + count − 1 with these seeds, the
    annealed exploration of e0, the actors' numpy snapshot and λ at its start."""

    e0: int
    count: int
    seeds: list[int]
    expl: Exploration
    lam: float
    actors: TeamParts
    plan_arm: int | None = None
    """The flight plan this chunk flies (`train.team.heading: planned`), else None."""


def excursion_target(cfg: RunConfig, e0: int) -> tuple[float, float] | None:
    """The point the chunk starting at episode e0 flies an excursion to, or None (its actor
    flies): with probability `train.excursion_share`, uniform over the area, from the stream
    `excursion/<e0>` (stateless, so a resumed run draws the same)."""
    share = cfg.train.explore.excursion_share
    if share <= 0:
        return None
    rng = stream(cfg.train.loop.seed, f"excursion/{e0}")
    if rng.random() >= share:
        return None
    a = cfg.scenario.area
    return (float(rng.uniform(a.x_min, a.x_max)), float(rng.uniform(a.y_min, a.y_max)))


def collect_chunk(run: _Run, chunk: Chunk) -> tuple[EpisodeBatch, EpisodeStats]:
    """Roll out one chunk of `run` (batched sim, or the AEC env) with its own noise stream."""
    critic_state = run.cfg.train.nets.reads_state
    if run.cfg.train.loop.aec:
        return collect_aec(run.world, chunk.actors, chunk.seeds[0], chunk.expl, run.noise, critic_state=critic_state)
    return collect_batched(run.world, chunk.actors, chunk.seeds, chunk.expl, run.noise, critic_state=critic_state)


class RunLoop:
    """One run's loop, chunk by chunk: `plan` (what to collect next), then — after the caller
    collected it (`collect_chunk`, or `marl_uav.training.population` for several runs in one sim
    batch) — `absorb` (replay, E updates, λ step, checks, log, checkpoint); `finish` writes the
    policy, the metrics and the curve. The caller runs plan/absorb under `flush_denormals`,
    then calls `close`, then `finish` (outside it, as `train` always did)."""

    def __init__(self, cfg: RunConfig, run: _Run, stage: rundir.RunStaging, progress: bool) -> None:
        t = cfg.train
        self.cfg, self.run, self.stage = cfg, run, stage
        work = stage.path
        dump_yaml(cfg, work / CONFIG)
        logged = range(0, run.done, t.loop.log_every)  # the rows before the checkpoint (`log`)
        rundir.restore_log(work / LOG, run.done, LOG_FIELDS, run.log_record, logged)
        self.seeds = episode_seeds(cfg)
        self.log_fh = (work / LOG).open("a", newline="")
        self.writer = csv.DictWriter(self.log_fh, fieldnames=LOG_FIELDS)
        self.tb = _tensorboard(work) if t.loop.tensorboard else None
        self.bar = tqdm(
            total=t.loop.episodes,
            initial=run.done,
            disable=not progress,
            desc=f"train {cfg.method}",
            unit="ep",
            dynamic_ncols=True,
        )
        self.t0 = time.perf_counter()
        self.start_done = run.done
        saved = run.log_values  # what the uninterrupted run's rows would repeat (empty: a new run)
        self.stats_u: dict[str, float] = {key: saved.get(key, float("nan")) for key in UPDATE_COLUMNS}
        self.diag: dict[str, float] = {key: saved.get(key, float("nan")) for key in DIAGNOSTIC_KEYS}
        self.diag_states = (
            DiagnosticStates.build(run.world, run.learner, seed=t.loop.seed, critic_state=t.nets.reads_state)
            if t.loop.diagnostics_every
            else None
        )
        self.recent_acc: list[float] = []

    @property
    def finished(self) -> bool:
        return self.run.done >= self.cfg.train.loop.episodes

    def plan(self) -> Chunk:
        t, run = self.cfg.train, self.run
        e0 = run.done
        count = min(t.loop.episodes_per_collect, t.loop.episodes - e0)
        tau_xi, tau_om, var = t.explore.temperatures(e0)
        seeds = [int(s) for s in self.seeds[e0 : e0 + count]]
        actors = run.actors.frozen()
        target = excursion_target(self.cfg, e0)
        if target is not None:  # this chunk's UAV flies an excursion (`train.excursion_share`)
            actors = dataclasses.replace(actors, uav=None, heading_part=FlyTo(target))
        planner, arm = run.learner.policy.plan, None
        if planner is not None:  # the flight plan this chunk flies (`heading: planned`)
            close_due_rounds(self.cfg, run.world, run.actors, planner, e0)
            arm = planner.assign(e0)
            actors = dataclasses.replace(actors, heading_part=planner.part(arm))
        return Chunk(e0, count, seeds, Exploration(tau_xi, tau_om, var), run.lam, actors, arm)

    def absorb(self, chunk: Chunk, batch: EpisodeBatch, st: EpisodeStats) -> None:
        """Everything a collected chunk leads to, in order."""
        run = self.run
        run.replay.add(with_fingerprint(batch, chunk.e0, self.cfg))
        planner = run.learner.policy.plan
        if planner is not None and chunk.plan_arm is not None:  # the episodes' returns, as logged
            planner.record(chunk.plan_arm, st.r_inf_B - chunk.lam * st.dev_km2_B)
        scale = float(np.max(np.abs(st.r_inf_B)) + run.lam * np.max(st.dev_km2_B))  # names the guard's cause
        guard = _Guard(_last_good(self.stage, chunk.e0), scale)
        updated = self.update_steps(chunk, guard)
        self.dual_step(st)
        self.check_actors(updated, chunk, guard)
        self.diagnose(chunk)
        self.log(chunk, st)
        run.done = chunk.e0 + chunk.count
        self.show_progress(chunk, st)
        self.checkpoint(chunk, guard)
        _after_chunk(run.done)

    def update_steps(self, chunk: Chunk, guard: _Guard) -> bool:
        """The chunk's E·updates_per_episode learner updates (none before the warm-up); each
        update's statistics must be finite. Whether any update ran."""
        t, run = self.cfg.train, self.run
        updated = False
        for _ in range(chunk.count * t.optim.updates_per_episode):
            if len(run.replay) >= t.optim.warmup_episodes:
                batch = run.replay.sample(t.optim.batch_episodes, run.replay_rng)
                stats = run.learner.update(batch, run.lam, chunk.expl, fingerprint_of(chunk.e0 + chunk.count - 1))
                rundir.check_finite_update(stats.as_dict(), run.lam, chunk.e0, guard.last_good, guard.scale)
                self.stats_u = {key: getattr(stats, key) for key in UPDATE_COLUMNS}
                updated = True
        return updated

    def dual_step(self, st: EpisodeStats) -> None:
        """The Lagrangian mode's λ ← clip(λ + lr·(d_dev − d_max)/d_max, 0, λ_max) (mean d_dev of the chunk)."""
        t, run = self.cfg.train, self.run
        if t.objective.lagrangian:
            d_max = self.cfg.scenario.reward.d_max_m
            viol = (float(np.mean(st.d_dev_m_B)) - d_max) / d_max
            run.lam = float(np.clip(run.lam + t.objective.lagrange_lr * viol, 0.0, t.objective.lagrange_max))

    def check_actors(self, updated: bool, chunk: Chunk, guard: _Guard) -> None:
        """The actors collect next: after a change, λ and every actor parameter must be finite."""
        run = self.run
        if updated or self.cfg.train.objective.lagrangian:
            rundir.check_finite_update({}, run.lam, chunk.e0, guard.last_good, guard.scale)
            actors = {"uav": run.learner.policy.uav, "inference": run.learner.policy.inference}
            rundir.check_finite_parameters(actors, chunk.e0, guard.last_good, guard.scale)

    def diagnose(self, chunk: Chunk) -> None:
        """The learning diagnostics every `diagnostics_every` episodes (and before any training)."""
        t, run = self.cfg.train, self.run
        if self.diag_states is not None and (chunk.e0 % t.loop.diagnostics_every < chunk.count or run.done == 0):
            self.diag = diagnose(run.learner, self.diag_states, chunk.expl, fingerprint_of(chunk.e0))

    def log(self, chunk: Chunk, st: EpisodeStats) -> None:
        """The chunk's `log.csv` rows (every `log_every` episodes and the last) and TensorBoard."""
        t = self.cfg.train
        wall = time.perf_counter() - self.t0
        for i in range(chunk.count):
            e = chunk.e0 + i
            if e % t.loop.log_every == 0 or e == t.loop.episodes - 1:
                row = self.row(chunk, st, i, wall).as_csv()
                self.writer.writerow(row)
                if self.tb is not None:
                    for key, v in row.items():
                        if key != "episode":
                            self.tb.add_scalar(key, v, e)
            self.recent_acc.append(float(st.accuracy_B[i]))

    def row(self, chunk: Chunk, st: EpisodeStats, i: int, wall: float) -> LogRow:
        """Episode e0 + i's log row."""
        lam, expl, periods = chunk.lam, chunk.expl, self.run.world.schedule.num_periods
        r_dev = -lam * float(st.dev_km2_B[i])
        return LogRow(
            episode=chunk.e0 + i,
            reward=float(st.r_inf_B[i]) + r_dev,
            reward_inference=float(st.r_inf_B[i]),
            reward_deviation=r_dev,
            accuracy=float(st.accuracy_B[i]),
            d_dev_m=float(st.d_dev_m_B[i]),
            offload_share=float(st.offload_share_B[i]),
            upload_ok_share=float(st.upload_ok_share_B[i]),
            lambda_=lam,
            tau_xi=expl.tau_xi,
            tau_omega=expl.tau_omega,
            noise_var=expl.noise_var,
            **self.stats_u,
            **self.diag,
            offload_share_min=float(st.attempts_BK[i].min()) / periods,
            offload_share_max=float(st.attempts_BK[i].max()) / periods,
            served_dist_m=float(st.served_dist_m_B[i]),
            served_dist_ref_m=float(st.served_dist_ref_m_B[i]),
            updates=self.run.learner.updates,
            wall_s=round(wall, 3),
        )

    def show_progress(self, chunk: Chunk, st: EpisodeStats) -> None:
        """The progress bar (its postfix every 50 episodes)."""
        run = self.run
        self.bar.update(chunk.count)
        if run.done % 50 < chunk.count:
            self.bar.set_postfix(
                acc=f"{np.mean(self.recent_acc[-100:]):.3f}",
                d_dev=f"{float(np.mean(st.d_dev_m_B)):.0f}",
                lam=f"{run.lam:.3g}",
                refresh=False,
            )

    def checkpoint(self, chunk: Chunk, guard: _Guard) -> None:
        """Every `checkpoint_every` episodes and at the end: the log flushed, every parameter
        checked finite (never checkpoint a NaN), the checkpoint written."""
        t, run = self.cfg.train, self.run
        if (
            t.loop.checkpoint_every and run.done % t.loop.checkpoint_every < chunk.count
        ) or run.done == t.loop.episodes:
            self.log_fh.flush()
            rundir.check_finite_parameters(run.learner.modules(), chunk.e0, guard.last_good, guard.scale)
            run.log_values = {**self.stats_u, **self.diag}
            run.log_record = (self.stage.path / LOG).read_bytes().decode()
            self.stage.save_checkpoint(run.state_dict())

    def close(self) -> None:
        self.bar.close()
        self.log_fh.close()
        if self.tb is not None:
            self.tb.close()

    def finish(self, wall: float | None = None) -> Path:
        """Policy, metrics (wall time: this loop's, or `wall` when given) and the training curve."""
        cfg, run, t = self.cfg, self.run, self.cfg.train
        wall = time.perf_counter() - self.t0 if wall is None else wall
        out = self.stage.path
        if run.learner.policy.plan is not None:  # a halving round that ended with the training
            close_due_rounds(cfg, run.world, run.actors, run.learner.policy.plan, run.done)
        torch_save_atomic(run.policy_state(), out / POLICY)
        trained = run.done - self.start_done
        summary = {
            "method": cfg.method,
            "trained": True,
            "episodes": t.loop.episodes,
            "episodes_this_session": trained,
            "wall_s_this_session": wall,
            "episodes_per_s": trained / wall if wall > 0 else float("nan"),
            "final_lambda": run.lam,
            "updates": run.learner.updates,
            "parameter_hash": run.learner.parameter_hash(),
            "machine": machine(),  # the hash is reproducible on the same CPU kind (marl_uav/machine.py)
        }
        summary.update(_last_means(out / LOG))
        if run.learner.policy.plan is not None:
            summary["flight_plan"] = run.learner.policy.plan.summary()
        merge_metrics(out, {"training": summary})
        return out


def _untrained(cfg: RunConfig, out: Path, *, resume: bool) -> Path:
    """The run directory of a team without a learned part: its config, an empty policy and a
    summary saying nothing was trained (`load_policy` and `marl-uav evaluate` read it as usual).
    `--out` must be new or empty, or (with resume) such a directory already."""
    check_creatable(out)
    redo = resume and (out / POLICY).is_file() and not rundir.holds_run(out)
    if out.is_dir() and any(out.iterdir()) and not redo:
        raise ConfigError(
            f"--out {out} exists and is not empty; choose a new or empty --out (--resume rewrites an untrained run)"
        )
    _check_evaluable(cfg)
    out.mkdir(parents=True, exist_ok=True)
    dump_yaml(cfg, out / CONFIG)
    torch_save_atomic({}, out / POLICY)
    merge_metrics(out, {"training": {"method": cfg.method, "trained": False, "episodes": 0}})
    return out


@dataclasses.dataclass(frozen=True)
class _Guard:
    """What a non-finite check's error names: the last good checkpoint and the reward scale."""

    last_good: str
    scale: float


def _last_good(stage: rundir.RunStaging, episode: int) -> str:
    if stage.committed:
        return f"the last good checkpoint is {stage.out / rundir.CHECKPOINT}; --resume continues from it"
    return f"no checkpoint was written before episode {episode}, so nothing was kept"


def _last_means(log_path: Path, last: int = 100) -> dict[str, float]:
    rows = rundir.read_log(log_path)[-last:]
    if not rows:
        return {}
    keys = (
        "reward",
        "accuracy",
        "d_dev_m",
        "offload_share",
        "upload_ok_share",
        *DIAGNOSTIC_KEYS,
        "offload_share_min",
        "offload_share_max",
        "served_dist_m",
        "served_dist_ref_m",
    )
    return {
        f"last{last}_{k}": float(np.nanmean([float(r.get(k) or "nan") for r in rows]))
        for k in keys
        if any(np.isfinite(float(r.get(k) or "nan")) for r in rows)
    }


def merge_metrics(out: Path, update: dict[str, Any]) -> None:
    data = rundir.read_metrics(out).data  # torn or edited by hand: a ConfigError naming it
    write_json(out / METRICS, {**data, **update})


def _tensorboard(out: Path) -> Any:
    try:
        from torch.utils.tensorboard import SummaryWriter
    except Exception:  # tensorboard not installed: the CSV log is the record
        return None
    return SummaryWriter(str(out / TENSORBOARD))
