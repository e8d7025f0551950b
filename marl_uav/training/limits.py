"""Will a run fit this machine? The memory a run allocates up front, estimated from its config
before anything is built, against the machine's physical memory.

The replay buffer (float32, `train.replay_episodes` × the per-episode arrays of
`replay.Episodes`), the episode-seed array (int64, `train.episodes`) and the networks
with their Adam moments and target copies are the allocations that grow with a config value;
`check_fits(cfg)` raises one `ConfigError` naming the estimate, the limit and the fields that
drive it. (Per-field maxima that do not depend on the machine are documented on the fields:
`MAX_GDS`, `MAX_SLOTS` in `marl_uav.config`, `MAX_EPISODES`, `MAX_HIDDEN`, `MAX_THREADS`,
`MAX_LR` in `marl_uav.training.config`.)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

from marl_uav.hdrl.replay import Episodes, field_shape
from marl_uav.memory import MEMORY_SHARE, check_memory, physical_memory
from marl_uav.schema import ConfigError
from marl_uav.training.config import RunConfig


def estimated_bytes(cfg: RunConfig) -> int:
    """The memory `cfg` allocates up front (an estimate from its sizes; see the module docstring)."""
    sc, t = cfg.scenario, cfg.train
    k, n, w = sc.num_gds, sc.flight.num_slots, sc.num_ratios
    p = sc.num_periods
    obs = 3 + sc.observation.per_gd_columns * k
    uav = obs + 2 * k
    state = uav + 2 * k
    sizes = {"B": 1, "N": n, "P": p, "K": k, "W": w, "D": obs, "U": uav, "C": state if t.nets.reads_state else 0}
    shapes = [field_shape(f.name, {**sizes, "1": 1}) for f in dataclasses.fields(Episodes)]
    per_episode = sum(math.prod(s) for s in shapes if s is not None)  # every field; the fingerprint's 1 included
    replay = 4 * t.optim.replay_episodes * per_episode
    seeds = 8 * t.loop.episodes
    hidden = max(t.nets.actor_hidden, t.nets.critic_hidden, t.nets.expert_hidden)
    critic_in = (state if t.nets.reads_state else obs) + k * (1 + w) + 1
    params = hidden * (uav + critic_in + k * obs + 2 * hidden) + hidden * (k + 2)
    nets = 4 * 4 * params  # float32 weights, two Adam moments, a target copy
    return int(replay + seeds + nets)


def check_fits(cfg: RunConfig) -> None:
    """ConfigError if the run's estimated memory exceeds `MEMORY_SHARE` of physical memory."""
    total = physical_memory()
    if total is None:
        return
    need, limit = estimated_bytes(cfg), int(MEMORY_SHARE * total)
    if need > limit:
        t, sc = cfg.train, cfg.scenario
        raise ConfigError(
            f"train: the run needs about {need / 2**30:.3g} GiB up front (replay, seeds, networks), over the "
            f"limit of {limit / 2**30:.3g} GiB ({MEMORY_SHARE:.0%} of this machine's memory); from "
            f"train.optim.replay_episodes={t.optim.replay_episodes}, train.loop.episodes={t.loop.episodes}, "
            f"scenario.gds.count={sc.num_gds}, scenario.flight.num_slots={sc.flight.num_slots}, hidden sizes "
            f"{t.nets.actor_hidden}/{t.nets.expert_hidden}/{t.nets.critic_hidden}; lower them"
        )


def check_population_fits(cfgs: Sequence[RunConfig]) -> None:
    """ConfigError if a population's members together (each `estimated_bytes`) exceed the limit:
    they train in one process at once."""
    if len(cfgs) < 2:
        return
    need = sum(estimated_bytes(c) for c in cfgs)
    t = cfgs[0].train
    check_memory(
        need,
        "train population",
        f"{len(cfgs)} members (replay, seeds, networks each)",
        f"the population size {len(cfgs)} (--seeds, --population-size) × "
        f"train.optim.replay_episodes={t.optim.replay_episodes}, train.loop.episodes={t.loop.episodes}",
    )
