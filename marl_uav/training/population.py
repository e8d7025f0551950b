"""Population training: S runs of one method (different seeds, or a few per-member scalars) in
one process, each writing exactly its single run's directory.

`train_population(cfgs, out_dirs, *, resume=False, progress=True) -> list[Path]`.

What is shared is the simulator: every chunk, the S members' episodes are rolled out as one
batch of the pure numpy sim (`collect_population`; rows [s·E, (s+1)·E) are member s's), each
member acting with its own actors and drawing its exploration noise from its own stream in its
single run's order (`_StackedTeam`). Everything else is the member's own single-run loop
(`trainer.RunLoop`: replay, `Learner.update`, λ step, checks, log, checkpoint), so each member
ends **bit-identical** to its single run (same parameter hash, same log; tested), its checkpoint
is a single-run checkpoint, and `--resume` continues each member from its own.

Why the updates are not batched (vmap / stacked weights): an update's cost is a fixed part plus
arithmetic proportional to the data, so stacking members saves only the fixed part, and
`torch.func.vmap(grad(·))` of the critic MLP over 3 members is *slower* than three plain
backward passes and not bit-identical (docs/training.md, "Population training"; timings:
docs/results/perf.md).

Members (`check_members`) must have equal configs except `MEMBER_FIELDS`; anything else differing
is a one-line `ConfigError` naming the fields, before anything is written.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from tqdm import tqdm

from agents.flight_plans import declared_paths
from agents.learned import Exploration, ExplorationNoise
from agents.team import Logits, TeamParts
from marl_uav.hdrl.replay import EpisodeBatch
from marl_uav.locks import dir_lock
from marl_uav.schema import ConfigError, to_dict
from marl_uav.sim.state import BatchState
from marl_uav.sim.world import World
from marl_uav.training import rundir, trainer
from marl_uav.training.collector import EpisodeStats, collect_batched
from marl_uav.training.config import RunConfig
from marl_uav.training.limits import check_population_fits

MEMBER_FIELDS = (
    "train.loop.seed",
    "train.explore.tau_xi0",
    "train.explore.tau_omega0",
    "train.explore.heading_noise_var0",
    "train.explore.decay",
    "train.optim.lr_actor",
    "train.optim.lr_critic",
    "scenario.reward.d_max_m",
)
"""The config fields population members may differ in: scalars that change no shape, no world
and nothing the shared sim batch needs (each member's update is its own)."""


def _flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and v:
            out.update(_flat(v, key + "."))
        else:
            out[key] = v
    return out


def flat_config(cfg: Any) -> dict[str, Any]:
    """A config as dotted key → value (`train.loop.seed` → 0)."""
    return _flat(to_dict(cfg))


def member_differences(a: RunConfig, b: RunConfig) -> list[str]:
    """The dotted config fields where `a` and `b` differ, outside `MEMBER_FIELDS`."""
    fa, fb = flat_config(a), flat_config(b)
    return sorted(k for k in fa.keys() | fb.keys() if fa.get(k) != fb.get(k) and k not in MEMBER_FIELDS)


def check_members(cfgs: Sequence[RunConfig], out_dirs: Sequence[str | Path]) -> None:
    """One-line `ConfigError` unless the configs can train as one population into `out_dirs`."""
    if not cfgs:
        raise ConfigError("train_population: no members (expected at least one config)")
    if len(cfgs) != len(out_dirs):
        raise ConfigError(f"train_population: {len(cfgs)} configs but {len(out_dirs)} output directories")
    resolved = [Path(o).resolve() for o in out_dirs]
    if len(set(resolved)) != len(resolved):
        raise ConfigError("train_population: two members share an output directory (expected one each)")
    for i, c in enumerate(cfgs[1:], start=1):
        diff = member_differences(cfgs[0], c)
        if diff:
            raise ConfigError(
                f"train_population: member {i} differs from member 0 in {', '.join(diff)} "
                f"(members may differ only in {', '.join(MEMBER_FIELDS)})"
            )


def train_population(
    cfgs: Sequence[RunConfig],
    out_dirs: Sequence[str | Path],
    *,
    resume: bool = False,
    progress: bool = True,
    threads: int = 1,
) -> list[Path]:
    """Train every member of the population into its own run directory (the single-run layout);
    returns the directories. Each member ends bit-identical to `trainer.train(cfg, out)`.

    `threads` > 1 runs the members' `absorb` (replay, updates, log, checkpoint) on that many
    threads at once — torch releases the GIL inside its kernels, so on idle cores the members'
    updates overlap; each member's ops still run single-threaded in one thread (train.threads
    kernels, subnormals flushed there too), so the results are the same bits."""
    check_members(cfgs, out_dirs)
    if threads < 1:
        raise ConfigError(f"train_population: threads must be >= 1, got {threads}")
    outs = [Path(o) for o in out_dirs]
    with ExitStack() as locks:  # one writer per run directory, every member's taken before any work
        for o in outs:
            locks.enter_context(dir_lock(o))
        return _train_population(cfgs, outs, resume=resume, progress=progress, threads=threads)


def _train_population(
    cfgs: Sequence[RunConfig], outs: list[Path], *, resume: bool, progress: bool, threads: int
) -> list[Path]:
    if not cfgs[0].train.team.learns_anything:
        return [trainer.train(c, o, resume=resume, progress=False) for c, o in zip(cfgs, outs)]
    check_population_fits(cfgs)  # the members allocate together: refuse before the first
    trainer.set_threads(cfgs[0])
    runs = [trainer.prepare_run(c, o, resume=resume) for c, o in zip(cfgs, outs)]  # writes nothing
    total = sum(c.train.loop.episodes for c in cfgs)
    with ExitStack() as stack:
        stages = [stack.enter_context(rundir.RunStaging(o)) for o in outs]
        loops: list[trainer.RunLoop] = []
        for c, r, s in zip(cfgs, runs, stages):
            loops.append(trainer.RunLoop(c, r, s, progress=False))
            stack.callback(loops[-1].close)
        bar = tqdm(
            total=total,
            initial=sum(r.done for r in runs),
            disable=None if progress else True,  # None: only on a terminal
            desc=f"train {cfgs[0].method} ×{len(cfgs)}",
            unit="ep",
            dynamic_ncols=True,
        )
        stack.callback(bar.close)
        pool = (
            stack.enter_context(ThreadPoolExecutor(threads, "population", initializer=_flush_in_thread))
            if threads > 1 and len(loops) > 1
            else None
        )
        t0 = time.perf_counter()
        with trainer.flush_denormals():
            while True:
                active = [lp for lp in loops if not lp.finished]
                if not active:
                    break
                chunks = [lp.plan() for lp in active]
                collected = collect_population([lp.run for lp in active], chunks)
                if pool is None:
                    for lp, chunk, (batch, st) in zip(active, chunks, collected):
                        lp.absorb(chunk, batch, st)
                else:
                    futures = [pool.submit(lp.absorb, ch, b, st) for lp, ch, (b, st) in zip(active, chunks, collected)]
                    errors = [e for e in (f.exception() for f in futures) if e is not None]  # waits for all
                    if errors:
                        raise errors[0]
                bar.update(sum(ch.count for ch in chunks))
        wall = time.perf_counter() - t0
        for lp in loops:
            lp.close()
        return [lp.finish(wall) for lp in loops]


def _flush_in_thread() -> None:
    """Subnormals flushed in a worker thread too (the CPU's flag is per thread)."""
    torch.set_flush_denormal(True)


# -- one sim batch for every member ------------------------------------------------------------------
def collect_population(
    runs: Sequence[trainer._Run], chunks: Sequence[trainer.Chunk]
) -> list[tuple[EpisodeBatch, EpisodeStats]]:
    """Every member's chunk rolled out in one batch of the sim (member s's rows are exactly what
    its own `trainer.collect_chunk` records); the AEC collector, or a part that draws from its own
    generator (the random parts, reseeded per collection) or an import-path part (it may hold state),
    collects member by member."""
    cfg = runs[0].cfg
    spec = cfg.train.team
    own = "random" in (spec.heading, spec.router, spec.experts) or spec.user_parts  # may hold state / draw
    if len(runs) == 1 or cfg.train.loop.aec or own:
        return [trainer.collect_chunk(r, ch) for r, ch in zip(runs, chunks)]
    team = _StackedTeam(chunks, [r.noise for r in runs])
    seeds = [s for ch in chunks for s in ch.seeds]
    batch, st = collect_batched(
        runs[0].world,
        cast(TeamParts, team),
        seeds,
        chunks[0].expl,
        runs[0].noise,
        critic_state=cfg.train.nets.reads_state,
    )
    return [(_rows(batch, sl), _rows(st, sl)) for sl in team.slices]


def _rows(x: Any, sl: slice) -> Any:
    """A batch/stats dataclass cut to the rows `sl` (copies: the replay and the log own them)."""
    return dataclasses.replace(
        x,
        **{
            f.name: getattr(x, f.name)[sl].copy()
            for f in dataclasses.fields(x)
            if isinstance(getattr(x, f.name), np.ndarray)
        },
    )


def _state_rows(st: BatchState, sl: slice) -> BatchState:
    """The sim state of the rows `sl` (views: parts only read it)."""
    return BatchState(
        slot=st.slot,
        q_B2=st.q_B2[sl],
        traj_BN2=st.traj_BN2[sl],
        samples_BPK=st.samples_BPK[sl],
        selected_BK=st.selected_BK[sl],
        ratio_idx_BK=st.ratio_idx_BK[sl],
        delivered_BK=st.delivered_BK[sl],
        seeds=tuple(st.seeds[sl]),
        shadow_db_BNK=None if st.shadow_db_BNK is None else st.shadow_db_BNK[sl],
        plan_outlook_BPC=None if st.plan_outlook_BPC is None else st.plan_outlook_BPC[sl],
    )


class _StackedTeam:
    """The members' acting parts over one sim batch (the `TeamParts` methods `collect_batched`
    calls): each member's rows go to that member's parts with that member's noise stream and
    exploration values, member after member within every call, so every stream sees the draws of
    its single run in the same order."""

    def __init__(self, chunks: Sequence[trainer.Chunk], noises: Sequence[ExplorationNoise]) -> None:
        self.parts = [ch.actors for ch in chunks]
        self.expls = [ch.expl for ch in chunks]
        self.noises = list(noises)
        self.first_seeds = [ch.seeds[0] for ch in chunks]
        edges = np.cumsum([0, *(ch.count for ch in chunks)])
        self.slices = [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]

    def reset(self, seed: int) -> None:
        for parts, s in zip(self.parts, self.first_seeds):
            parts.reset(s)

    def planned_paths(self, b: int) -> np.ndarray | None:
        """Each member's declared flight plans on its rows (`agents.flight_plans.declared_paths`), or None."""
        per = [declared_paths(p, sl.stop - sl.start) for p, sl in zip(self.parts, self.slices)]
        if all(x is None for x in per):
            return None
        if any(x is None for x in per) or sum(len(x) for x in per if x is not None) != b:
            raise ValueError("population: every member's heading must declare a flight plan, or none")
        return np.concatenate([x for x in per if x is not None])

    def logits(self, obs_BD: np.ndarray) -> Logits | None:
        per = [p.logits(obs_BD[sl]) for p, sl in zip(self.parts, self.slices)]
        if per[0] is None:
            return None
        return (
            np.concatenate([lg[0] for lg in per if lg is not None]),
            np.concatenate([lg[1] for lg in per if lg is not None]),
        )

    def _each(self, st: BatchState, logits: Logits | None) -> Any:
        for s, sl in enumerate(self.slices):
            yield (
                self.parts[s],
                sl,
                _state_rows(st, sl),
                None if logits is None else (logits[0][sl], logits[1][sl]),
                self.noises[s],
                self.expls[s],
            )

    def explore_selection(
        self, world: World, st: BatchState, logits: Logits | None, noise: ExplorationNoise, expl: Exploration
    ) -> tuple[np.ndarray, np.ndarray]:
        out = [p.explore_selection(world, st_s, lg, ns, ex) for p, _, st_s, lg, ns, ex in self._each(st, logits)]
        return np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out])

    def explore_ratios(
        self,
        world: World,
        st: BatchState,
        logits: Logits | None,
        selected_BK: np.ndarray,
        noise: ExplorationNoise,
        expl: Exploration,
    ) -> tuple[np.ndarray, np.ndarray]:
        out = [
            p.explore_ratios(world, st_s, lg, selected_BK[sl], ns, ex)
            for p, sl, st_s, lg, ns, ex in self._each(st, logits)
        ]
        return np.concatenate([o[0] for o in out]), np.concatenate([o[1] for o in out])

    def explore_heading(
        self, world: World, st: BatchState, uav_obs_BD: np.ndarray, noise: ExplorationNoise, expl: Exploration
    ) -> np.ndarray:
        return np.concatenate(
            [p.explore_heading(world, st_s, uav_obs_BD[sl], ns, ex) for p, sl, st_s, _, ns, ex in self._each(st, None)]
        )
