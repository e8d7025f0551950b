"""`marl-uav bench`: throughput of the envs and the batched simulator, against tic-tac-toe.

A bench is a table of *sections* (`SECTIONS`); each section is a function
`(BenchOptions) -> list[Row]` (`marl_uav.timing`). `marl-uav bench` runs every section (or those
named by `--section`): the envs' `env`, `torchrl` and `sb3` and the trainer's `train`,
`train_full`, `train_population` and `train_ours` (below). Every figure is the median over `repeats`
timed runs, each of `budget_s` seconds (or a fixed amount of work in `quick` mode).
`bench_payload` / `perf_markdown` turn the rows into the committed, dated performance table
(docs/results/bench.json and docs/results/perf.md).

The `env` section measures, in one process:
* AEC agent-turns/s at K = 4 with random actions through `marl_uav.env()` (PettingZoo's standard
  wrapper), looping `for a in env.agent_iter(): obs, ... = env.last();
  env.step(None if done else env.action_space(a).sample())`;
* the same loop on `pettingzoo.classic.tictactoe_v3` (sampling with the action mask);
* parallel-env slots/s (actions pre-sampled from the agents' spaces, cycled, so the figure is the
  env's cost, not Gymnasium's sampling);
* batched-core episode-slots/s for B ∈ {1, 64, 1024}: sim `decide` at decision slots, `advance`
  and the observation vectors (`observation`, `uav_observation`) every slot, with random
  headings/scores/ratios drawn in advance, each episode's `reset` included; and at B = 1024 the
  same with the resets not timed (drawing B named data streams per episode dominates there);
* for transparency, the AEC figure under PettingZoo's unmodified `OrderEnforcingWrapper`;
and prints the ratios AEC / tic-tac-toe and batched(B=1024) / AEC slots/s.

The trainer's sections:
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
import importlib.util
import json
import os
import tempfile
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import torch

import marl_uav
from marl_uav.config import load_scenario
from marl_uav.envs.coinference import CoInferenceEnv
from marl_uav.machine import machine
from marl_uav.sim import World, advance, decide, observation, reset, uav_observation
from marl_uav.sim.offload import top_u
from marl_uav.timing import BenchOptions, Row, Section, Work, measure, whole_episodes
from marl_uav.training.collector import Exploration, collect_batched
from marl_uav.training.config import RunConfig, load_run_config
from marl_uav.training.population import train_population
from marl_uav.training.rundir import LOG, read_log
from marl_uav.training.trainer import _Run, episode_seeds, fingerprint_of, train, with_fingerprint


def run(options: BenchOptions, sections: list[str] | None = None) -> list[Row]:
    """The rows of the sections named (default: all of `SECTIONS`, in its order)."""
    names = list(SECTIONS) if not sections else sections
    unknown = [s for s in names if s not in SECTIONS]
    if unknown:
        raise ValueError(f"bench: unknown section(s) {unknown}; available: {list(SECTIONS)}")
    rows: list[Row] = []
    for s in names:
        rows += SECTIONS[s](options)
    return rows


def aec_turns(make_env: Callable[[], Any], seed: int, masked: bool) -> Callable[[float], tuple[int, float]]:
    """Random-action agent turns through `env.agent_iter()` for about `budget` seconds."""
    env = make_env()
    env.reset(seed=seed)
    for i, a in enumerate(env.possible_agents):
        env.action_space(a).seed(seed + i)

    def episode() -> int:
        turns = 0
        env.reset()
        for a in env.agent_iter():
            obs, _, term, trunc, _ = env.last()
            if term or trunc:
                action = None
            elif masked:
                action = env.action_space(a).sample(obs["action_mask"])
            else:
                action = env.action_space(a).sample()
            env.step(action)
            turns += 1
        return turns

    return lambda budget: whole_episodes(budget, episode)


def parallel_slots(make_env: Callable[[], Any], seed: int) -> Callable[[float], tuple[int, float]]:
    env = make_env()
    env.reset(seed=seed)
    pool = {a: [env.action_space(a).sample() for _ in range(64)] for a in env.possible_agents}

    def episode() -> int:
        env.reset()
        i = 0
        while env.agents:
            j = i & 63
            env.step({a: pool[a][j] for a in env.agents})
            i += 1
        return i

    return lambda budget: whole_episodes(budget, episode)


def batched_slots(world: Any, batch: int, seed: int, *, include_reset: bool = True) -> Work:
    """Episode-slots/s of the batched core: per slot `decide` (at decision slots), `advance` and
    the observation vectors. With include_reset=False the timer stops around each episode's
    `reset` (B named data streams drawn per episode: most of the cost at large B)."""
    n, k = world.num_slots, world.num_gds
    rng = np.random.default_rng(seed)
    theta = rng.uniform(-np.pi, np.pi, size=(n, batch))
    sel = np.stack([top_u(rng.random((batch, k)), world.cfg.offload.max_offload) for _ in range(n)])
    idx = rng.integers(0, len(world.ratios_W), size=(n, batch, k))
    seeds = list(range(batch))
    decision = [world.schedule.is_decision(s) for s in range(n)]

    def work(budget: float) -> tuple[int, float]:
        count = 0
        spent = 0.0
        while True:
            t0 = time.perf_counter()
            st = reset(world, seeds)
            t1 = time.perf_counter()
            for s in range(n):
                if decision[s]:
                    decide(world, st, sel[s], idx[s])
                advance(world, st, theta[s])
                uav_observation(world, st, observation(world, st))
            spent += time.perf_counter() - (t0 if include_reset else t1)
            count += n * batch
            if spent >= budget:
                return count, spent

    return work


def env_section(options: BenchOptions) -> list[Row]:
    warnings.filterwarnings("ignore", module="pettingzoo")
    from pettingzoo.classic import tictactoe_v3
    from pettingzoo.utils.wrappers import OrderEnforcingWrapper

    ov = [*options.overrides, "gds.count=4"]
    cfg = load_scenario(None, ov)
    world = World.build(cfg)
    seed = options.seed
    aec_name = "aec_turns_per_s (K=4, marl_uav.env())"
    plain_name = "aec_turns_per_s (K=4, plain OrderEnforcingWrapper)"
    step_name = "batched_core_step_slots_per_s (B=1024, resets not timed)"
    works: dict[str, Work] = {
        aec_name: aec_turns(lambda: marl_uav.env(scenario=cfg), seed, False),
        # the same env under PettingZoo's unmodified wrapper (env() forwards the per-turn reads in one hop)
        plain_name: aec_turns(lambda: OrderEnforcingWrapper(CoInferenceEnv(cfg)), seed, False),
        "tictactoe_v3_turns_per_s": aec_turns(tictactoe_v3.env, seed, True),
        "parallel_slots_per_s (K=4)": parallel_slots(lambda: marl_uav.parallel_env(scenario=cfg), seed),
    }
    units = dict.fromkeys(works, "turns/s")
    units["parallel_slots_per_s (K=4)"] = "slots/s"
    for b in (1, 64, 1024):
        works[f"batched_core_slots_per_s (B={b})"] = batched_slots(world, b, seed)
    works[step_name] = batched_slots(world, 1024, seed, include_reset=False)
    res = measure(works, options)
    rows = [Row("env", name, med, units.get(name, "episode-slots/s"), runs) for name, (med, runs) in res.items()]
    aec = res[aec_name][0]
    ttt = res["tictactoe_v3_turns_per_s"][0]
    # AEC slots/s from the same figure: turns per episode are fixed by the schedule (N uav turns,
    # and per decision slot one router turn and U expert turns).
    turns_per_episode = world.num_slots + int(world.schedule.is_decision_N.sum()) * (1 + cfg.offload.max_offload)
    aec_slots = aec * world.num_slots / turns_per_episode
    b1024 = res["batched_core_slots_per_s (B=1024)"][0]
    rows.append(Row("env", "aec_slots_per_s (derived)", aec_slots, "slots/s"))
    rows.append(Row("env", "ratio aec / tictactoe (turns/s)", aec / ttt, "x"))
    rows.append(Row("env", "ratio plain-wrapper aec / tictactoe (turns/s)", res[plain_name][0] / ttt, "x"))
    rows.append(Row("env", "ratio batched B=1024 / aec (slots/s)", b1024 / aec_slots, "x"))
    rows.append(Row("env", "ratio batched B=1024 steps only / aec (slots/s)", res[step_name][0] / aec_slots, "x"))
    return rows


def torchrl_steps(make_env: Callable[[], Any], seed: int) -> Work:
    """Env-slots/s of a TorchRL env under random actions from its own spec (`rand_action`), one
    whole episode per timed unit: `reset`, then `rand_action` + `step` + `step_mdp` per slot."""
    import torch
    from torchrl.envs.utils import step_mdp

    env = make_env()
    env.set_seed(seed)
    torch.manual_seed(seed)
    width = int(env.batch_size[0]) if len(env.batch_size) else 1

    def episode() -> int:
        td = env.reset()
        slots = 0
        while True:
            td = env.step(env.rand_action(td))
            slots += 1
            if bool(td["next", "done"].all()):
                return slots * width
            td = step_mdp(td)

    return lambda budget: whole_episodes(budget, episode)


def torchrl_section(options: BenchOptions) -> list[Row]:
    """The batched TorchRL env (`marl_uav.torchrl_env`) at B = 1, 64, 1024 against TorchRL's
    `PettingZooWrapper` over the parallel env (K = 4; the `ecosystem` extra)."""
    warnings.filterwarnings("ignore", module="torchrl")
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    cfg = load_scenario(None, [*options.overrides, "gds.count=4"])
    groups = {"uav": ["uav"], "router": ["router"], "experts": [f"expert_{k}" for k in range(cfg.num_gds)]}
    wrapper = "PettingZooWrapper(parallel_env) slots/s (K=4)"
    works: dict[str, Work] = {
        wrapper: torchrl_steps(
            lambda: PettingZooWrapper(marl_uav.parallel_env(scenario=cfg), group_map=groups), options.seed
        )
    }

    def batched(b: int) -> Callable[[], Any]:
        return lambda: marl_uav.torchrl_env(scenario=cfg, num_envs=b)

    for b in (1, 64, 1024):
        works[f"torchrl_env episode-slots/s (K=4, B={b})"] = torchrl_steps(batched(b), options.seed)
    res = measure(works, options)
    rows = [Row("torchrl", name, med, "slots/s", runs) for name, (med, runs) in res.items()]
    for b in (1, 1024):
        ratio = res[f"torchrl_env episode-slots/s (K=4, B={b})"][0] / res[wrapper][0]
        rows.append(Row("torchrl", f"ratio torchrl_env B={b} / PettingZooWrapper", ratio, "x"))
    return rows


def sb3_ppo_steps(make_venv: Callable[[], Any], seed: int, n_steps: int) -> Work:
    """SB3 timesteps/s of `PPO("MlpPolicy", venv, n_steps, batch_size=128, n_epochs=2)` (the
    SuperSuit recipe's settings) learning on `make_venv()`: collection and updates, one rollout
    of `n_steps` × num_envs per `learn` call, until the budget is spent."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed

    torch.set_num_threads(1)  # tiny networks: threads only add contention
    set_random_seed(seed)
    venv = make_venv()
    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=128, n_epochs=2, verbose=0)
    chunk = n_steps * venv.num_envs

    def work(budget: float) -> tuple[int, float]:
        count, t0 = 0, time.perf_counter()
        while True:
            model.learn(total_timesteps=chunk, reset_num_timesteps=False)
            count += chunk
            elapsed = time.perf_counter() - t0
            if elapsed >= budget:
                return count, elapsed

    return work


def sb3_section(options: BenchOptions) -> list[Row]:
    """SB3 PPO training the router (K = 4; the `ecosystem` extra): through the native VecEnv
    (`marl_uav.single_agent_vec_env("router")`, B = 16 and 64, one timestep = one router decision)
    against the SuperSuit path (`examples/sb3_ppo_parallel.py`'s chain on the parallel box view,
    2 envs: one timestep = one agent's slot, so the router's decisions are D / (N·(2 + K)) of
    them). Same PPO settings; the rows give SB3's timesteps/s and the router's own steps/s."""
    warnings.filterwarnings("ignore", module="supersuit")
    import supersuit as ss

    cfg = load_scenario(None, [*options.overrides, "gds.count=4"])
    world = World.build(cfg)
    decisions = int(world.schedule.is_decision_N.sum())
    n_steps = 32 if options.quick else 128  # rollouts of n_steps × num_envs: multiples of the batch (128)

    def supersuit() -> Any:
        pe = marl_uav.parallel_env(scenario=cfg, box_actions=True)
        pe = ss.agent_indicator_v0(ss.pad_action_space_v0(ss.pad_observations_v0(pe)))
        vec = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(pe), 2, num_cpus=0, base_class="stable_baselines3")
        vec.venv.reset(seed=options.seed)  # SuperSuit's vec env has no seed() (docs/ecosystem.md)
        return vec

    def native(b: int) -> Callable[[], Any]:
        return lambda: marl_uav.single_agent_vec_env("router", scenario=cfg, num_envs=b)

    ss_name = "PPO via SuperSuit (parallel box view, 2 envs, K=4) SB3 timesteps/s"
    names = {b: f"PPO router via native VecEnv (K=4, B={b}) router steps/s" for b in (16, 64)}
    works: dict[str, Work] = {ss_name: sb3_ppo_steps(supersuit, options.seed, n_steps)}
    for b, name in names.items():
        works[name] = sb3_ppo_steps(native(b), options.seed, n_steps)
    res = measure(works, options)
    rows = [Row("sb3", name, med, "steps/s", runs) for name, (med, runs) in res.items()]
    ss_router = res[ss_name][0] * decisions / (world.num_slots * (2 + cfg.num_gds))
    rows.append(Row("sb3", "PPO via SuperSuit router steps/s (derived)", ss_router, "steps/s"))
    for b, name in names.items():
        rows.append(Row("sb3", f"ratio native B={b} / SuperSuit (router steps/s)", res[name][0] / ss_router, "x"))
        rows.append(
            Row("sb3", f"ratio native B={b} / SuperSuit (SB3 timesteps/s)", res[name][0] / res[ss_name][0], "x")
        )
    return rows


# -- the trainer's sections ---------------------------------------------------------------------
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


SECTIONS: dict[str, Section] = {
    "env": env_section,
    **({"torchrl": torchrl_section} if importlib.util.find_spec("torchrl") is not None else {}),  # `ecosystem` extra
    **({"sb3": sb3_section} if importlib.util.find_spec("stable_baselines3") is not None else {}),  # `ecosystem` extra
    "train": train_section,
    "train_full": train_full_section,
    "train_population": train_population_section,
    "train_ours": train_ours_section,
}
"""Every section `marl-uav bench` runs, in order (`--section NAME` picks some)."""


# -- the committed performance table -----------------------------------------------------------


def load_average() -> tuple[float, float, float] | None:
    """The 1/5/15-minute load average (None where the OS has none): how busy the cores were."""
    try:
        one, five, fifteen = os.getloadavg()
    except OSError:
        return None
    return (one, five, fifteen)


def bench_payload(
    options: BenchOptions,
    rows: list[Row],
    *,
    command: str,
    note: str = "",
    started_utc: str,
    load_before: tuple[float, float, float] | None,
) -> dict[str, Any]:
    """What `marl-uav bench --json` writes: when, where (`marl_uav.machine`, the cores and their
    load before and after), how (`command`, `note`, the options) and the rows."""
    return {
        "generated_utc": started_utc,
        "finished_utc": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "command": command,
        "note": note,
        "machine": {**machine(), "cores": os.cpu_count()},
        "load_average_before": load_before,
        "load_average_after": load_average(),
        "options": asdict(options),
        "rows": [asdict(r) for r in rows],
    }


def perf_markdown(payload: dict[str, Any], json_name: str = "bench.json") -> str:
    """The performance page (docs/results/perf.md) rendered from a `bench_payload`: a header
    saying when, on what and under which load it was measured, then one table per section."""
    m = payload["machine"]

    def load(v: Any) -> str:
        return "not recorded" if v is None else " / ".join(f"{x:.1f}" for x in v)

    lines = [
        "# Performance: `marl-uav bench`",
        "",
        f"Generated by `{payload['command']}` ({payload['generated_utc']} – {payload['finished_utc']});",
        f"the rows are in [{json_name}]({json_name}). Every figure is the median of the timed runs listed",
        "beside it (the runs of a section are interleaved, so a background job slows them alike).",
        "",
        f"* machine: {m['cpu_model']}, {m['cores']} cores, torch {m['torch']} (CPU capability "
        f"{m['cpu_capability']}), numpy {m['numpy']}",
        f"* load average (1 / 5 / 15 min) before: {load(payload['load_average_before'])}; "
        f"after: {load(payload['load_average_after'])}",
        f"* options: {payload['options']['repeats']} repeats of {payload['options']['budget_s']:g} s"
        + (" (quick: indicative only)" if payload["options"]["quick"] else ""),
    ]
    if payload.get("note"):
        lines.append(f"* conditions: {payload['note']}")
    sections: dict[str, list[dict[str, Any]]] = {}
    for r in payload["rows"]:
        sections.setdefault(r["section"], []).append(r)
    for name, rows in sections.items():
        lines += ["", f"## {name}", "", "| measure | median | unit | runs |", "|---|---:|---|---|"]
        for r in rows:
            runs = ", ".join(f"{x:.4g}" for x in r["runs"])
            lines.append(f"| {r['name']} | {r['value']:.4g} | {r['unit']} | {runs} |")
    return "\n".join(lines) + "\n"


# -- the SB3 figures quoted in docs/ecosystem.md -------------------------------------------------

SB3_DOC_MARKERS = ("<!-- sb3-bench:begin -->", "<!-- sb3-bench:end -->")
"""The block of docs/ecosystem.md that `sb3_markdown` renders (`python -m marl_uav.tools.bench`)."""


def sb3_markdown(payload: dict[str, Any], json_name: str = "results/bench_sb3.json") -> str:
    """The `sb3` section's rows of a `bench_payload` as the table docs/ecosystem.md quotes."""
    v = {r["name"]: r["value"] for r in payload["rows"] if r["section"] == "sb3"}
    m = payload["machine"]
    ss_steps = v["PPO via SuperSuit (parallel box view, 2 envs, K=4) SB3 timesteps/s"]
    ss_router = v["PPO via SuperSuit router steps/s (derived)"]
    lines = [
        f"`{payload['command']}` ({payload['generated_utc']}; {m['cpu_model']}, {m['cores']} cores, load "
        f"{' / '.join(f'{x:.1f}' for x in payload['load_average_before'] or ())} before; [{json_name}]({json_name})):",
        "PPO `MlpPolicy`, `n_steps=128` per env, `batch_size=128`, `n_epochs=2`, 1 torch thread, K = 4,",
        "collection and updates timed together (medians of interleaved runs).",
        "",
        "| SB3 PPO on the router through | SB3 timesteps/s | router steps/s | router steps/s vs SuperSuit |",
        "|---|---:|---:|---:|",
        f"| SuperSuit chain, parallel box view, 2 envs (all agents) | {ss_steps:,.0f} | {ss_router:,.0f} (derived) "
        "| 1× |",
    ]
    for b in (16, 64):
        router = v[f"PPO router via native VecEnv (K=4, B={b}) router steps/s"]
        lines.append(
            f"| native `VecEnv`, B = {b} (the router alone) | {router:,.0f} | {router:,.0f} | "
            f"**{v[f'ratio native B={b} / SuperSuit (router steps/s)']:.0f}×** |"
        )
    lo, hi = (v[f"ratio native B={b} / SuperSuit (SB3 timesteps/s)"] for b in (16, 64))
    lines += [
        "",
        f"In SB3's own unit (timesteps/s) the native env is {lo:.1f}× (B = 16) to {hi:.1f}× (B = 64) the",
        "SuperSuit chain's: PPO's update costs the same per sample in both, but in the chain a sample is",
        "one agent's slot, and only the router's decisions (D per episode of N slots: D of every",
        "N·(2 + K) samples) train the router; natively every sample is a router decision, and one sim",
        "call serves all B episodes.",
    ]
    return "\n".join(lines)


def write_sb3_doc(doc: Path, bench_json: Path) -> None:
    """Put `sb3_markdown` of `bench_json` into `doc` between `SB3_DOC_MARKERS`."""
    text = doc.read_text()
    begin, end = SB3_DOC_MARKERS
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    doc.write_text(f"{head}{begin}\n{sb3_markdown(json.loads(bench_json.read_text()))}\n{end}{tail}")


if __name__ == "__main__":
    root = Path(__file__).resolve().parents[2]
    write_sb3_doc(root / "docs" / "ecosystem.md", root / "docs" / "results" / "bench_sb3.json")
