"""Experience collection: roll out E episodes with exploration and return them as whole-episode
arrays for the replay.

Two paths, one acting rule (`agents.learned`):
* `collect_batched` — the fast path: E episodes in lockstep through the pure numpy simulator;
* `collect_aec` — one episode through the PettingZoo AEC env, driven by `Agent` adapters (a
  mapping agent-id → Agent). Same seed and parameters ⇒ the same arrays as the batched path with
  E = 1 (tested), so the trainer can show it trains the same through the public env.

The noise comes from one numpy generator in a fixed order (see `ExplorationNoise`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agents.base import ExpertPart, HeadingPart, RouterPart
from agents.learned import (
    ExplorationNoise,
    explore_decision,
    heading_mean,
    inference_logits,
    learned_agents,
    to_action_heading,
)
from agents.networks import (
    InferenceActor,
    MoEInference,
    MonolithicInference,
    NumpyInference,
    NumpyUAVActor,
    UAVActor,
)
from marl_uav.evaluation.metrics import served_distances
from marl_uav.sim import advance, decide, global_state, observation, reset, uav_observation
from marl_uav.sim.core import M2_PER_KM2, local_inference_reward
from marl_uav.sim.geometry import path_deviation
from marl_uav.sim.offload import top_u
from marl_uav.sim.schedule import UAV
from marl_uav.sim.state import BatchState
from marl_uav.sim.world import World
from marl_uav.training.replay import EpisodeBatch


@dataclass(frozen=True)
class Exploration:
    """Annealed exploration settings of one collection: (τ_ξ, τ_ω, σ²)."""

    tau_xi: float
    tau_omega: float
    noise_var: float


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


@dataclass
class Actors:
    """What acts while collecting: learned networks, or heuristic parts where a method
    prescribes them (FT's heading, GI's router and experts)."""

    uav: UAVActor | NumpyUAVActor | None
    inference: InferenceActor | NumpyInference | None
    heading_part: HeadingPart | None = None
    router_part: RouterPart | None = None
    expert_part: ExpertPart | None = None

    def frozen(self) -> Actors:
        """The same actors with the networks replaced by numpy snapshots (fast small-batch acting;
        take one per collection, after the last update)."""
        return Actors(
            uav=NumpyUAVActor(self.uav) if isinstance(self.uav, UAVActor) else self.uav,
            inference=(
                NumpyInference(self.inference)
                if isinstance(self.inference, (MoEInference, MonolithicInference))
                else self.inference
            ),
            heading_part=self.heading_part,
            router_part=self.router_part,
            expert_part=self.expert_part,
        )


class _Recorder:
    def __init__(self, world: World, b: int, dims: tuple[int, int, int | None]) -> None:
        n, p = world.num_slots, world.schedule.num_periods
        k, w = world.num_gds, len(world.ratios_W)
        d, u, c = dims
        f = np.float32
        self.obs = np.zeros((b, n, d), f)
        self.uav_obs = np.zeros((b, n, u), f)
        self.critic_obs = np.zeros((b, n, c), f) if c is not None else None
        self.theta = np.zeros((b, n), f)
        self.r_inf = np.zeros((b, n), f)
        self.r_local = np.zeros((b, n), f)
        self.dev_km2 = np.zeros((b, n), f)
        self.zxi = np.zeros((b, p, k), f)
        self.zom = np.zeros((b, p, k, w), f)
        self.xi = np.zeros((b, p, k), f)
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
        self.r_local[row, world.schedule.period_end(period)] = r_local[0] if isinstance(row, int) else r_local

    def batch(self) -> EpisodeBatch:
        return EpisodeBatch(
            obs=self.obs,
            uav_obs=self.uav_obs,
            critic_obs=self.critic_obs,
            theta=self.theta,
            r_inf=self.r_inf,
            r_local=self.r_local,
            dev_km2=self.dev_km2,
            zxi=self.zxi,
            zom=self.zom,
            xi=self.xi,
        )

    def stats(self, world: World, traj_BN2: np.ndarray) -> EpisodeStats:
        tasks = world.schedule.num_periods * world.num_gds
        served, served_ref = served_distances(world, traj_BN2, self.attempt_BPK)
        return EpisodeStats(
            d_dev_m_B=path_deviation(traj_BN2, world.ref_xy_N2),
            accuracy_B=self.correct / tasks,
            r_inf_B=self.r_inf.astype(np.float64).sum(axis=1),
            dev_km2_B=self.dev_km2.astype(np.float64).sum(axis=1),
            offload_share_B=self.attempts / tasks,
            upload_ok_share_B=np.divide(self.ok, self.attempts, out=np.zeros_like(self.ok), where=self.attempts > 0),
            attempts_BK=self.attempts_BK,
            served_dist_m_B=served,
            served_dist_ref_m_B=served_ref,
        )


def _one_hot(idx_BK: np.ndarray, w: int) -> np.ndarray:
    return (idx_BK[..., None] == np.arange(w)).astype(np.float32)


def collect_batched(
    world: World,
    actors: Actors,
    seeds: Sequence[int],
    expl: Exploration,
    noise: ExplorationNoise,
    *,
    critic_state: bool,
    relaxation: str = "softmax",
) -> tuple[EpisodeBatch, EpisodeStats]:
    """Roll out len(seeds) episodes in lockstep with exploration (`relaxation`: how ẑ_ξ is
    recorded, `train.relaxation`)."""
    st = reset(world, seeds)
    b, k, w = st.batch, world.num_gds, len(world.ratios_W)
    u = world.cfg.offload.max_offload
    sch = world.schedule
    o0 = observation(world, st)
    dims = (o0.shape[1], o0.shape[1] + 2 * k, global_state(world, st).shape[1] if critic_state else None)
    rec = _Recorder(world, b, dims)
    sigma = math.sqrt(expl.noise_var)
    for n in range(world.num_slots):
        o = o0 if n == 0 else observation(world, st)
        if sch.is_decision_N[n]:
            p = sch.period_of(n)
            if actors.inference is not None:
                zxi, zom = inference_logits(actors.inference, o)
                d = explore_decision(
                    zxi,
                    zom,
                    noise.gumbel((b, k)),
                    noise.gumbel((b, k, w)),
                    tau_xi=expl.tau_xi,
                    tau_omega=expl.tau_omega,
                    max_offload=u,
                    relaxation=relaxation,
                )
                sel, idx = d.selected_BK, d.ratio_idx_BK
                rec.zxi[:, p], rec.zom[:, p] = d.zxi_BK, d.zom_BKW
            else:
                assert actors.router_part is not None and actors.expert_part is not None
                sel = top_u(actors.router_part.scores(world, st, explore=False), u)
                idx = np.where(sel, actors.expert_part.ratio_indices(world, st, sel, explore=False), 0)
                rec.zxi[:, p], rec.zom[:, p] = sel, _one_hot(idx, w)
            rec.xi[:, p] = sel
            decide(world, st, sel, idx)
        uo = uav_observation(world, st, o)
        if actors.uav is not None:
            th = to_action_heading(heading_mean(actors.uav, uo) + sigma * noise.normal(b), wrap=actors.uav.residual)
        else:
            assert actors.heading_part is not None
            th = to_action_heading(actors.heading_part.heading(world, st, explore=False))
        if rec.critic_obs is not None:
            rec.critic_obs[:, n] = global_state(world, st)
        res = advance(world, st, th)
        rec.obs[:, n], rec.uav_obs[:, n], rec.theta[:, n] = o, uo, th
        rec.r_inf[:, n] = res.reward_inference_B
        rec.dev_km2[:, n] = res.deviation_sq_B / M2_PER_KM2
        if res.period_end:
            rec.period_end(world, st, sch.period_of(n), res.correct_BK, res.offloaded_BK, res.upload_ok_BK)
    return rec.batch(), rec.stats(world, st.traj_BN2)


def collect_aec(
    world: World,
    actors: Actors,
    seed: int,
    expl: Exploration,
    noise: ExplorationNoise,
    *,
    critic_state: bool,
    relaxation: str = "softmax",
) -> tuple[EpisodeBatch, EpisodeStats]:
    """Roll out one episode through the PettingZoo AEC env (`marl_uav.raw_env`) with the learned
    `Agent` adapters; records the same arrays as `collect_batched`."""
    from marl_uav.envs.coinference import raw_env

    if actors.uav is None or actors.inference is None:
        raise ValueError("collect_aec drives learned agents only (methods hdrl_moe, hdrl, hdrl_ue, decentralised)")
    k = world.num_gds
    env = raw_env(scenario=world.cfg, table=world.table, split=world.split)
    agents, stash = learned_agents(
        actors.uav,
        actors.inference,
        num_gds=k,
        max_offload=world.cfg.offload.max_offload,
        noise=noise,
        tau_xi=expl.tau_xi,
        tau_omega=expl.tau_omega,
        noise_var=expl.noise_var,
        relaxation=relaxation,
    )
    env.reset(seed=int(seed))
    uw = env.unwrapped
    o0 = uw.observe("router")
    dims = (o0.shape[0], o0.shape[0] + 2 * k, uw.state().shape[0] if critic_state else None)
    rec = _Recorder(world, 1, dims)
    sch = world.schedule
    n = 0
    for agent in env.agent_iter():
        obs, _, term, trunc, _ = env.last()
        if term or trunc:
            env.step(None)
            continue
        action = agents[agent].act(obs, explore=True)
        if agent == UAV:
            rec.obs[0, n] = uw.observe("router")
            rec.uav_obs[0, n] = obs
            rec.theta[0, n] = action[0]
            if rec.critic_obs is not None:
                rec.critic_obs[0, n] = uw.state()
            if sch.is_decision_N[n]:
                p, d = sch.period_of(n), stash.decision
                assert d is not None
                rec.zxi[0, p], rec.zom[0, p], rec.xi[0, p] = d.zxi_BK[0], d.zom_BKW[0], d.selected_BK[0]
        env.step(action)
        if agent == UAV:
            info = uw.infos[UAV]
            rec.r_inf[0, n] = info["reward_inference"]
            rec.dev_km2[0, n] = info["deviation_sq"] / M2_PER_KM2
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
    return rec.batch(), rec.stats(world, traj)
