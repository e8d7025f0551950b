"""Training sections of `marl-uav bench` (registered with `marl_uav.tools.bench` on import).

* `train` — steady-state HDRL-MoE training throughput (episodes/s, one collected episode plus one
  64-episode update each, the paper's loop) at K ∈ {4, 16, 64} with U = K/2, plus K = 4 with
  `episodes_per_collect = 4`; the replay is pre-filled so every timed episode includes its
  update. Also the projected wall time of 5,000 episodes at K = 4.
* `train_full` — a real 5,000-episode HDRL-MoE run at K = 4 (the main job's training budget, no
  evaluation, synthetic table: the data do not change the cost), timed end to end. About two
  minutes; `--quick` runs 100 episodes and reports their time scaled to 5,000.

torch runs with `train.threads` (1) threads, as in training.
"""

from __future__ import annotations

import tempfile
import time

import torch

from marl_uav.tools.bench import BenchOptions, Row, register_section
from marl_uav.training.collector import Exploration
from marl_uav.training.config import RunConfig, load_run_config


def _cfg(options: BenchOptions, extra: list[str]) -> RunConfig:
    return load_run_config(None, [f"scenario.{o}" for o in options.overrides] + extra)


def _episodes_per_s(cfg: RunConfig, budget_s: float, repeats: int) -> tuple[float, tuple[float, ...]]:
    from marl_uav.training.trainer import _Run, episode_seeds, fingerprint_of, with_fingerprint

    t = cfg.train
    torch.set_num_threads(max(1, t.threads))
    run = _Run(cfg)
    seeds = [int(s) for s in episode_seeds(cfg)]
    expl = Exploration(*t.temperatures(0))
    from marl_uav.training.collector import collect_batched

    batch, _ = collect_batched(run.world, run.actors.frozen(), seeds[: t.batch_episodes], expl, run.noise,
                               critic_state=t.critic_input == "state")  # fmt: skip
    run.replay.add(with_fingerprint(batch, 0, cfg))
    e = t.batch_episodes
    e_per = t.episodes_per_collect

    def chunk() -> None:
        nonlocal e
        b, _ = collect_batched(run.world, run.actors.frozen(), seeds[e : e + e_per], expl, run.noise,
                               critic_state=t.critic_input == "state")  # fmt: skip
        run.replay.add(with_fingerprint(b, e, cfg))
        for _ in range(e_per * t.updates_per_episode):
            run.learner.update(run.replay.get(run.replay.sample_indices(t.batch_episodes, run.replay_rng)),
                               run.lam, expl, fingerprint_of(e))  # fmt: skip
        e = (e + e_per) % (len(seeds) - e_per)

    chunk()  # warm-up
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
    runs_sorted = sorted(runs)
    return runs_sorted[len(runs) // 2], tuple(runs)


def train_section(options: BenchOptions) -> list[Row]:
    budget = 0.3 if options.quick else max(2.0, options.budget_s * 3)
    repeats = 1 if options.quick else options.repeats
    rows = []
    k4 = None
    for k, extra in ((4, []), (16, []), (64, []), (4, ["train.episodes_per_collect=4"])):
        cfg = _cfg(options, [f"scenario.gds.count={k}", f"scenario.offload.max_offload={k // 2}", *extra])
        value, runs = _episodes_per_s(cfg, budget, repeats)
        tag = f"episodes/s K={k}" + (" E=4" if extra else "")
        rows.append(Row("train", tag, value, "ep/s", runs))
        if k == 4 and not extra:
            k4 = (value, runs)
    assert k4 is not None
    rows.append(Row("train", "projected 5000 ep K=4", 5000 / k4[0], "s", tuple(5000 / r for r in k4[1])))
    return rows


def train_full_section(options: BenchOptions) -> list[Row]:
    from marl_uav.training.trainer import train

    episodes = 100 if options.quick else 5000
    cfg = _cfg(options, [f"train.episodes={episodes}", "train.checkpoint_every=0", "train.tensorboard=false"])
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        train(cfg, tmp, progress=False)
        wall = time.perf_counter() - t0
    name = "5000-episode run K=4 (wall)" if not options.quick else "100-episode run ×50 K=4"
    scale = 5000 / episodes
    return [Row("train", name, wall * scale, "s", (wall * scale,))]


register_section("train", train_section)
register_section("train_full", train_full_section)
