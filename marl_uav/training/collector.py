"""Experience collection: roll out E episodes with exploration and return them as whole-episode
arrays for the replay.

Two paths, one acting rule (`agents.team.TeamParts`, built from the run's team spec):
* `collect_batched` — the fast path: E episodes in lockstep through the pure numpy simulator;
* `collect_aec` — one episode through the PettingZoo AEC env, driven agent by agent by the
  team's `Agent`s (`TeamParts.agents`). Same seed and parameters ⇒ the same arrays as the batched
  path with E = 1 (tested, for every part), so the trainer trains the same through the public env.

The replay records what the critic sees: the relaxed ẑ_ξ / ẑ_ω of a learned router / learned
experts, the hard choices of a heuristic part as one-hots; θ as flown. The noise comes from one
numpy generator in a fixed order (see `agents.team`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agents.flight_plans import declared_paths
from agents.learned import Exploration, ExplorationNoise
from agents.team import TeamParts
from marl_uav.envs.coinference import raw_env
from marl_uav.evaluation.metrics import served_distances
from marl_uav.hdrl.replay import EpisodeBatch, Episodes, field_shape
from marl_uav.sim import advance, decide, global_state, observation, reset, uav_observation
from marl_uav.sim.core import M2_PER_KM2, local_inference_reward
from marl_uav.sim.geometry import path_deviation
from marl_uav.sim.observe import declare_plan
from marl_uav.sim.schedule import UAV
from marl_uav.sim.state import BatchState
from marl_uav.sim.world import World

__all__ = ["EpisodeStats", "Exploration", "collect_aec", "collect_batched"]


@dataclass(frozen=True, eq=False)
class EpisodeStats:
    """Per-episode summaries of a collection (B episodes)."""

    d_dev_m_B: np.ndarray
    accuracy_B: np.ndarray
    r_inf_B: np.ndarray
    """Σ_n r_inf[n] (= −Σ CE)."""
    dev_km2_B: np.ndarray
    """Σ_n ‖q[n] − q_ref[n]‖² (km²)."""
    offload_share_B: np.ndarray
    """Share of (GD, period) tasks with an upload attempt (ξ = 1, ω > 0)."""
    upload_ok_share_B: np.ndarray
    """Successes / attempts (NaN-free: 0 when no attempt)."""
    attempts_BK: np.ndarray
    """Upload attempts per GD over the episode (for the per-GD offload shares)."""
    served_dist_m_B: np.ndarray
    """Mean horizontal UAV–GD distance over the window slots of every upload attempt (NaN
    without attempts): how close the flight comes to the GDs it serves."""
    served_dist_ref_m_B: np.ndarray
    """The same distance from the reference checkpoints of those slots (what following the duty
    path would have given the same attempts)."""


class _Recorder:
    """The episodes being collected and the counts behind their statistics. `episodes` holds every
    field of `replay.Episodes` whose sizes the collection knows, zeros to start with (the critic's
    observation only with its width `dims[2]`; the fingerprint, size 1, is the trainer's)."""

    def __init__(self, world: World, b: int, dims: tuple[int, int, int | None]) -> None:
        n, p = world.num_slots, world.schedule.num_periods
        k, w = world.num_gds, len(world.ratios_W)
        d, u, c = dims
        sizes = {"B": b, "N": n, "P": p, "K": k, "W": w, "D": d, "U": u, **({} if c is None else {"C": c})}
        shapes = {f.name: field_shape(f.name, sizes) for f in dataclasses.fields(Episodes)}
        self.episodes = EpisodeBatch(**{name: np.zeros(s, np.float32) for name, s in shapes.items() if s is not None})
        self.correct = np.zeros(b)
        self.attempts = np.zeros(b)
        self.ok = np.zeros(b)
        self.attempts_BK = np.zeros((b, k))
        self.attempt_BPK = np.zeros((b, p, k), dtype=bool)

    def period_end(
        self,
        world: World,
        st: BatchState,
        period: int,
        correct: np.ndarray,
        att: np.ndarray,
        ok: np.ndarray,
        row: int | slice = slice(None),
    ) -> None:
        """Book a period's end: counts, and the local-answer baseline of its reward."""
        self.correct[row] += correct.sum(axis=-1)
        self.attempts[row] += att.sum(axis=-1)
        self.ok[row] += ok.sum(axis=-1)
        self.attempts_BK[row] += att
        self.attempt_BPK[row, period] = att
        r_local = local_inference_reward(world, st, period)
        self.episodes.r_local_BN[row, world.schedule.period_end(period)] = (
            r_local[0] if isinstance(row, int) else r_local
        )

    def stats(self, world: World, traj_BN2: np.ndarray) -> EpisodeStats:
        tasks = world.schedule.num_periods * world.num_gds
        served, served_ref = served_distances(world, traj_BN2, self.attempt_BPK)
        return EpisodeStats(
            d_dev_m_B=path_deviation(traj_BN2, world.ref_xy_N2),
            accuracy_B=self.correct / tasks,
            r_inf_B=self.episodes.r_inf_BN.astype(np.float64).sum(axis=1),
            dev_km2_B=self.episodes.dev_km2_BN.astype(np.float64).sum(axis=1),
            offload_share_B=self.attempts / tasks,
            upload_ok_share_B=np.divide(self.ok, self.attempts, out=np.zeros_like(self.ok), where=self.attempts > 0),
            attempts_BK=self.attempts_BK,
            served_dist_m_B=served,
            served_dist_ref_m_B=served_ref,
        )


def collect_batched(
    world: World,
    team: TeamParts,
    seeds: Sequence[int],
    expl: Exploration,
    noise: ExplorationNoise,
    *,
    critic_state: bool,
) -> tuple[EpisodeBatch, EpisodeStats]:
    """Roll out len(seeds) episodes in lockstep with exploration (random parts reseeded with
    the first episode's seed)."""
    st = reset(world, seeds)
    paths = declared_paths(team, st.batch)
    if paths is not None:  # a `planned` heading's flight plans (the outlook of `outlook_of: plan`)
        declare_plan(world, st, paths)
    team.reset(int(seeds[0]))
    b, k = st.batch, world.num_gds
    sch = world.schedule
    o0 = observation(world, st)
    dims = (o0.shape[1], o0.shape[1] + 2 * k, global_state(world, st).shape[1] if critic_state else None)
    rec = _Recorder(world, b, dims)
    ep = rec.episodes
    for n in range(world.num_slots):
        o = o0 if n == 0 else observation(world, st)
        if sch.is_decision_N[n]:
            p = sch.period_of(n)
            logits = team.logits(o)
            sel, ep.zxi_BPK[:, p] = team.explore_selection(world, st, logits, noise, expl)
            idx, ep.zom_BPKW[:, p] = team.explore_ratios(world, st, logits, sel, noise, expl)
            ep.xi_BPK[:, p] = sel
            decide(world, st, sel, idx)
        uo = uav_observation(world, st, o)
        th = team.explore_heading(world, st, uo, noise, expl)
        if ep.critic_obs_BNC is not None:
            ep.critic_obs_BNC[:, n] = global_state(world, st)
        res = advance(world, st, th)
        ep.obs_BND[:, n], ep.uav_obs_BNU[:, n], ep.theta_BN[:, n] = o, uo, th
        ep.r_inf_BN[:, n] = res.reward_inference_B
        ep.dev_km2_BN[:, n] = res.deviation_sq_B / M2_PER_KM2
        if res.period_end:
            rec.period_end(world, st, sch.period_of(n), res.correct_BK, res.offloaded_BK, res.upload_ok_BK)
    return ep, rec.stats(world, st.traj_BN2)


def collect_aec(
    world: World,
    team: TeamParts,
    seed: int,
    expl: Exploration,
    noise: ExplorationNoise,
    *,
    critic_state: bool,
) -> tuple[EpisodeBatch, EpisodeStats]:
    """Roll out one episode through the PettingZoo AEC env (`marl_uav.raw_env`), each agent id
    acting through the team's `Agent` (`TeamParts.agents`); records the same arrays as
    `collect_batched`."""
    k = world.num_gds
    env = raw_env(scenario=world.cfg, table=world.table, split=world.split)
    agents, stash = team.agents(env, noise, expl)
    env.reset(seed=int(seed))
    team.reset(int(seed))
    uw = env.unwrapped
    o0 = uw.observe("router")
    dims = (o0.shape[0], o0.shape[0] + 2 * k, uw.state().shape[0] if critic_state else None)
    rec = _Recorder(world, 1, dims)
    ep = rec.episodes
    sch = world.schedule
    n = 0
    for agent in env.agent_iter():
        obs, _, term, trunc, _ = env.last()
        if term or trunc:
            env.step(None)
            continue
        action = agents[agent].act(obs, explore=True)
        if agent == UAV:
            ep.obs_BND[0, n] = uw.observe("router")
            ep.uav_obs_BNU[0, n] = obs
            ep.theta_BN[0, n] = action[0]
            if ep.critic_obs_BNC is not None:
                ep.critic_obs_BNC[0, n] = uw.state()
            if sch.is_decision_N[n]:
                p = sch.period_of(n)
                assert stash.slot == n and stash.zxi_BK is not None and stash.zom_BKW is not None
                assert stash.selected_BK is not None
                ep.zxi_BPK[0, p], ep.zom_BPKW[0, p], ep.xi_BPK[0, p] = (
                    stash.zxi_BK[0],
                    stash.zom_BKW[0],
                    stash.selected_BK[0],
                )
        env.step(action)
        if agent == UAV:
            info = uw.infos[UAV]
            ep.r_inf_BN[0, n] = info["reward_inference"]
            ep.dev_km2_BN[0, n] = info["deviation_sq"] / M2_PER_KM2
            if sch.is_period_end_N[n]:
                rec.period_end(
                    world,
                    uw.sim_state,
                    sch.period_of(n),
                    np.asarray(info["correct"], dtype=bool),
                    np.asarray(info["offloaded"], dtype=bool),
                    np.asarray(info["upload_ok"], dtype=bool),
                    row=0,
                )
            n += 1
    traj = uw.sim_state.traj_BN2.copy()
    env.close()
    return ep, rec.stats(world, traj)
