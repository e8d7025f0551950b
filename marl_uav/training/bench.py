"""Training sections of `marl-uav bench` (listed in `marl_uav.tools.bench.SECTIONS`).

* `train` — steady-state HDRL-MoE training throughput (episodes/s, one collected episode plus one
  64-episode update each, the paper's loop) at K ∈ {4, 16, 64} with U = K/2, plus K = 4 with
  `episodes_per_collect = 4`; the replay is pre-filled so every timed episode includes its
  update. Beside each K (E = 1) the median time to collect one episode and of one
  `Learner.update` on `train.batch_episodes` (64) episodes. Also the projected wall time of
  5,000 episodes at K = 4.
* `train_full` — a real 5,000-episode HDRL-MoE run at K = 4 (the main job's training budget, no
  evaluation, synthetic table: the data do not change the cost), timed end to end. About two
  minutes; `--quick` runs 100 episodes and reports their time scaled to 5,000.
* `train_population` — S = 3 seeds trained as one population (`marl_uav.training.population`)
  against the same three runs one after the other, back to back: episodes/s and the speed-up,
  over the whole runs and after the warm-up, at K = 4 (members updated on 1 and on 2 threads)
  and K = 16.
* `train_ours` — issue 21's cost bars: `train`'s steady state at K ∈ {4, 16, 64} and `train_full`'s
  5,000-episode K = 4 run for the structured learner (`OURS`) and the accuracy recipe
  (`ACCURACY`), each without and with the actor step's row budget (`ACTOR_ROWS`).

torch runs with `train.threads` (1) threads, as in training.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

import torch

from marl_uav.timing import BenchOptions, Row
from marl_uav.training.collector import Exploration, collect_batched
from marl_uav.training.config import RunConfig, load_run_config
from marl_uav.training.population import train_population
from marl_uav.training.rundir import LOG, read_log
from marl_uav.training.trainer import _Run, episode_seeds, fingerprint_of, train, with_fingerprint


def _cfg(options: BenchOptions, extra: list[str]) -> RunConfig:
    return load_run_config(None, [f"scenario.{o}" for o in options.overrides] + extra)


def _median(values: list[float]) -> float:
    return sorted(values)[len(values) // 2]


def _episodes_per_s(cfg: RunConfig, budget_s: float, repeats: int) -> tuple[float, tuple[float, ...], float, float]:
    """(median episodes/s, every timed run's, median ms collecting one episode, median ms of one
    `Learner.update`) in steady state: the replay pre-filled, each chunk collected then updated."""
    t = cfg.train
    torch.set_num_threads(max(1, t.loop.threads))
    run = _Run(cfg)
    seeds = [int(s) for s in episode_seeds(cfg)]
    expl = Exploration(*t.explore.temperatures(0))
    batch, _ = collect_batched(
        run.world,
        run.actors.frozen(),
        seeds[: t.optim.batch_episodes],
        expl,
        run.noise,
        critic_state=t.nets.reads_state,
    )
    run.replay.add(with_fingerprint(batch, 0, cfg))
    e = t.optim.batch_episodes
    e_per = t.loop.episodes_per_collect

    collect_ms: list[float] = []
    update_ms: list[float] = []

    def chunk() -> None:
        nonlocal e
        t0 = time.perf_counter()
        b, _ = collect_batched(
            run.world,
            run.actors.frozen(),
            seeds[e : e + e_per],
            expl,
            run.noise,
            critic_state=t.nets.reads_state,
        )
        run.replay.add(with_fingerprint(b, e, cfg))
        t1 = time.perf_counter()
        collect_ms.append(1e3 * (t1 - t0) / e_per)
        for _ in range(e_per * t.optim.updates_per_episode):
            run.learner.update(
                run.replay.sample(t.optim.batch_episodes, run.replay_rng), run.lam, expl, fingerprint_of(e)
            )
            t2 = time.perf_counter()
            update_ms.append(1e3 * (t2 - t1))
            t1 = t2
        e = (e + e_per) % (len(seeds) - e_per)

    chunk()  # warm-up
    collect_ms.clear()
    update_ms.clear()
    runs = []
    for _ in range(repeats):
        n, t0 = 0, time.perf_counter()
        while True:
            chunk()
            n += e_per
            dt = time.perf_counter() - t0
            if dt >= budget_s:
                break
        runs.append(n / dt)
    return _median(runs), tuple(runs), _median(collect_ms), _median(update_ms)


def train_section(options: BenchOptions) -> list[Row]:
    budget = 0.3 if options.quick else max(2.0, options.budget_s * 3)
    repeats = 1 if options.quick else options.repeats
    rows = []
    k4 = None
    for k, extra in ((4, []), (16, []), (64, []), (4, ["train.episodes_per_collect=4"])):
        cfg = _cfg(options, [f"scenario.gds.count={k}", f"scenario.offload.max_offload={k // 2}", *extra])
        value, runs, collect, update = _episodes_per_s(cfg, budget, repeats)
        tag = f"K={k}" + (" E=4" if extra else "")
        rows.append(Row("train", f"episodes/s {tag}", value, "ep/s", runs))
        if not extra:
            rows.append(Row("train", f"collect one episode {tag}", collect, "ms", (collect,)))
            rows.append(Row("train", f"one update (64 episodes) {tag}", update, "ms", (update,)))
        if k == 4 and not extra:
            k4 = (value, runs)
    assert k4 is not None
    rows.append(Row("train", "projected 5000 ep K=4", 5000 / k4[0], "s", tuple(5000 / r for r in k4[1])))
    return rows


def train_full_section(options: BenchOptions, extra: tuple[str, ...] = ()) -> list[Row]:
    episodes = 100 if options.quick else 5000
    cfg = _cfg(options, [f"train.episodes={episodes}", "train.checkpoint_every=0", "train.tensorboard=false", *extra])
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        train(cfg, tmp, progress=False)
        wall = time.perf_counter() - t0
    name = "5000-episode run K=4 (wall)" if not options.quick else "100-episode run ×50 K=4"
    scale = 5000 / episodes
    return [Row("train", name, wall * scale, "s", (wall * scale,))]


def _steady_rate(run_dir: Path, after: int) -> float:
    """Episodes/s of one run after episode `after` (from log.csv's wall_s column)."""
    rows = [r for r in read_log(run_dir / LOG) if int(float(r["episode"])) >= after]
    if len(rows) < 2:
        return float("nan")
    de = float(rows[-1]["episode"]) - float(rows[0]["episode"])
    dt = float(rows[-1]["wall_s"]) - float(rows[0]["wall_s"])
    return de / dt if dt > 0 else float("nan")


def _population_pair(cfgs: list[RunConfig], tmp: Path, tag: str, steady_after: int, threads: int) -> list[Row]:
    """Three sequential single runs, then the same members as one population, back to back."""
    total = sum(c.train.loop.episodes for c in cfgs)
    t0 = time.perf_counter()
    singles = [train(c, tmp / f"{tag}-single{i}", progress=False) for i, c in enumerate(cfgs)]
    seq = time.perf_counter() - t0
    t0 = time.perf_counter()
    members = train_population(
        cfgs, [tmp / f"{tag}-member{i}" for i in range(len(cfgs))], progress=False, threads=threads
    )
    pop = time.perf_counter() - t0
    s = len(cfgs)
    seq_steady = float(sum(_steady_rate(d, steady_after) for d in singles) / s)
    pop_steady = s * _steady_rate(members[0], steady_after)
    return [
        Row("train_population", f"{tag}: {s} sequential runs", total / seq, "ep/s", (total / seq,)),
        Row("train_population", f"{tag}: population S={s}", total / pop, "ep/s", (total / pop,)),
        Row("train_population", f"{tag}: speed-up (wall)", seq / pop, "x", (seq / pop,)),
        Row(
            "train_population",
            f"{tag}: speed-up after ep {steady_after}",
            pop_steady / seq_steady,
            "x",
            (pop_steady / seq_steady,),
        ),
    ]


def train_population_section(options: BenchOptions) -> list[Row]:
    """`train_population`: S = 3 seeds as one population vs three sequential single runs (real
    runs end to end, same episodes each, train.threads = 1), at K = 4 (also with the members
    updated on 2 threads, `train_population(threads=2)`) and K = 16.
    The steady-state rows time the episodes after the warm-up (log.csv's wall_s)."""
    episodes = 100 if options.quick else 300
    after = 70 if options.quick else 100
    common = [f"train.episodes={episodes}", "train.checkpoint_every=0", "train.tensorboard=false"]
    cases: list[tuple[str, list[str], int]] = [("K=4", [], 1), ("K=4 population-threads=2", [], 2)]
    if not options.quick:
        cases.append(("K=16", ["scenario.gds.count=16", "scenario.offload.max_offload=8"], 1))
    rows: list[Row] = []
    try:
        with tempfile.TemporaryDirectory() as tmp:
            # warm-up: the first run of a process pays the imports (plots, the optimiser's); time neither side with it
            train(_cfg(options, [*common[1:], "train.episodes=3"]), Path(tmp) / "warm-up", progress=False)
            for tag, extra, threads in cases:
                cfgs = [_cfg(options, [*common, *extra, f"train.seed={s}"]) for s in range(3)]
                rows += _population_pair(cfgs, Path(tmp), tag.replace(" ", "_").replace("=", ""), after, threads)
    finally:
        torch.set_num_threads(1)
    return rows


OURS = ("train.critic_arch=factorised", "train.actor_arch=equivariant", "scenario.observation.extra_features=true")
"""Issue 21's learner: the per-GD factorised critic, GD-equivariant actors, the GDs' features in o[n]."""


ACTOR_ROWS = "train.actor_gd_rows=768"
"""The actor step within 768 per-GD rows: 16 of the 64 episodes at K = 4 (12 periods × 4 GDs), one
at K = 64 (docs/results/structured_reruns.md)."""


ACCURACY = (
    *OURS,
    "scenario.observation.outlook=true",
    "scenario.observation.outlook_of=plan",
    "scenario.reward.inference=expected_errors",
    "train.expert_mask=outlook",
    "train.team.heading=planned",
    "train.plan_grid=5",
    "train.plan_explore=0.7",
    "train.plan_eval_episodes=300",
)
"""The recipe configs/train/structured_accuracy.yaml as overrides (a test pins them to the file)."""


QUICK_PLANS = ("train.plan_grid=3", "train.plan_eval_episodes=20")
"""`--quick`'s 100-episode recipe run: 14 plans (5 × 5 would leave its halving rounds fewer
episodes than plans) scored on 20 episodes."""


def _gating(k: int) -> tuple[str, ...]:
    """The recipes' rule: the router trained by the gating step alone where U = K/2 ≥ 8."""
    return ("train.router_update=gating",) if k // 2 >= 8 else ()


def train_ours_section(options: BenchOptions) -> list[Row]:
    """`train_ours`: issue 21's cost bars for its learner (`OURS`) — steady-state episodes/s as
    `train` at K ∈ {4, 16, 64} (U = K/2) and K = 64's share of K = 4's (bar: ≥ 0.4), the same with
    the actor step's row budget (`ACTOR_ROWS`), and the accuracy recipe (`ACCURACY`, with
    `_gating`) without and with the budget (a planned team's snapshot flies its planner's leader,
    as after the exploration); then real 5,000-episode K = 4 runs end to end as `train_full` — the
    default path's and each variant's (the recipe's exploration rounds included) — and each
    variant's wall over the default's (bar: no slower). `--quick`: 100-episode runs scaled to 5,000."""
    budget = 0.3 if options.quick else max(2.0, options.budget_s * 3)
    repeats = 1 if options.quick else options.repeats
    rows: list[Row] = []
    recipes = ("accuracy recipe", f"accuracy recipe {ACTOR_ROWS}")
    variants: tuple[tuple[str, tuple[str, ...], bool], ...] = (
        ("ours", OURS, False),
        (f"ours {ACTOR_ROWS}", (*OURS, ACTOR_ROWS), False),
        (recipes[0], ACCURACY, True),
        (recipes[1], (*ACCURACY, ACTOR_ROWS), True),
    )
    for tag, extra, gated in variants:
        rate: dict[int, float] = {}
        for k in (4, 16, 64):
            gate = _gating(k) if gated else ()
            cfg = _cfg(options, [f"scenario.gds.count={k}", f"scenario.offload.max_offload={k // 2}", *extra, *gate])
            rate[k], runs, _, _ = _episodes_per_s(cfg, budget, repeats)
            rows.append(Row("train", f"{tag} episodes/s K={k}", rate[k], "ep/s", runs))
        rows.append(Row("train", f"{tag} K=64 / K=4", rate[64] / rate[4], "x", (rate[64] / rate[4],)))
    walls: dict[str, Row] = {}
    full = (("default", ()), *((tag, extra) for tag, extra, _ in variants))
    for name, over in full:
        quick_plans = QUICK_PLANS if options.quick and name in recipes else ()
        wall = train_full_section(options, (*over, *quick_plans))[0]
        walls[name] = wall
        rows.append(dataclasses.replace(wall, name=f"{name}: {wall.name}"))
    for name, _, _ in variants:
        ratio = walls[name].value / walls["default"].value
        rows.append(Row("train", f"{name} / default wall, 5000 ep K=4", ratio, "x", (ratio,)))
    return rows
