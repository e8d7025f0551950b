"""Learned actors as batched parts / teams and as PettingZoo `Agent`s.

Learned parts read only the simulator's observation vectors (`sim.observation`,
`sim.uav_observation`), never privileged state. The exploration rule (paper §IV-C) lives here,
once, and both the trainer's batched collector and the AEC adapters call it:

* decision slot: logits z_ξ (K), z_ω (K, W) from the inference actor; Gumbel noise g_ξ, g_ω
  (drawn in that order, for every GD); relaxed vectors ẑ = softmax((z + g) / τ); the hard
  decision is top-U of (z + g)_ξ and argmax of (z + g)_ω — the ranking of the relaxed vectors,
  computed before the softmax so that a tiny τ (κ^e annealing) cannot underflow them into ties;
* every slot: θ = clip(π_UAV(o ⊕ ξ ⊕ ω) + σ·ε, −π, π), ε ~ N(0, 1), rounded to float32 (the
  AEC action space's dtype) so both paths send the sim the same number.

Deterministic use (explore=False): top-U of z_ξ, argmax z_ω, θ = π_UAV.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from agents.base import ComposedTeam, TeamPolicy
from agents.networks import InferenceActor, NumpyInference, NumpyUAVActor, UAVActor
from marl_uav.sim.observe import observation, uav_observation
from marl_uav.sim.offload import top_u
from marl_uav.sim.rng import stream
from marl_uav.sim.schedule import ROUTER, UAV, expert_name
from marl_uav.sim.state import BatchState
from marl_uav.sim.world import World

PI32 = float(np.float32(math.pi))
"""float32(π) (slightly above π): the AEC env accepts headings in [−PI32, PI32]; clipping to
±π in float64 then rounding to float32 lands on ±PI32."""


# -- the acting rule, shared by every path --------------------------------------------------------
def inference_logits(actor: InferenceActor | NumpyInference, obs_BD: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(z_ξ (B, K), z_ω (B, K, W)) as float32 numpy (a torch actor, or its numpy snapshot)."""
    if isinstance(actor, NumpyInference):
        return actor(np.asarray(obs_BD, dtype=np.float32))
    with torch.inference_mode():
        zxi, zom = actor(torch.from_numpy(np.ascontiguousarray(obs_BD, dtype=np.float32)))
    return zxi.numpy(), zom.numpy()


def heading_mean(actor: UAVActor | NumpyUAVActor, uav_obs_BD: np.ndarray) -> np.ndarray:
    """π_UAV's heading (B,) float64 (a torch actor, or its numpy snapshot)."""
    if isinstance(actor, NumpyUAVActor):
        return actor(np.asarray(uav_obs_BD, dtype=np.float32)).astype(np.float64)
    with torch.inference_mode():
        th = actor(torch.from_numpy(np.ascontiguousarray(uav_obs_BD, dtype=np.float32)))
    return th.numpy().astype(np.float64)


def to_action_heading(theta_B: np.ndarray, *, wrap: bool = False) -> np.ndarray:
    """Clip to [−π, π] (the paper's clip) and round to float32, as the AEC Box action holds it.
    `wrap=True` (a residual UAV actor, whose headings are angles around the duty path's
    direction) wraps into [−π, π] instead, so noise near ±π turns the UAV the short way round
    rather than piling up at the clip."""
    if wrap:
        theta_B = np.arctan2(np.sin(theta_B), np.cos(theta_B))
    return np.clip(theta_B, -math.pi, math.pi).astype(np.float32).astype(np.float64)


def _softmax(x: np.ndarray, tau: float) -> np.ndarray:
    z = x / tau
    z = z - z.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=-1, keepdims=True)


def relaxed_top_k_np(scores: np.ndarray, k: int, tau: float) -> np.ndarray:
    """numpy spelling of `agents.networks.relaxed_top_k` (successive softmax; the collector's
    relaxed ẑ_ξ under `train.relaxation = relaxed_topk`), float64."""
    s = np.asarray(scores, dtype=np.float64)
    alpha = np.zeros_like(s)
    out = np.zeros_like(s)
    tiny = np.finfo(np.float32).tiny  # the torch spelling's clamp (float32 learner)
    for _ in range(k):
        s = s + np.log(np.maximum(1.0 - alpha, tiny))
        alpha = _softmax(s, tau)
        out = out + alpha
    return out


@dataclass(frozen=True, eq=False)
class ExploredDecision:
    """One decision slot's exploration outcome for B episodes."""

    selected_BK: np.ndarray
    ratio_idx_BK: np.ndarray
    """Index into Ω; 0 where not selected."""
    zxi_BK: np.ndarray
    """Relaxed ẑ_ξ = softmax((z_ξ + g_ξ)/τ_ξ)."""
    zom_BKW: np.ndarray
    """Relaxed ẑ_ω = softmax((z_ω + g_ω)/τ_ω) of every GD (masked by ξ where it is used)."""


def explore_decision(
    zxi_BK: np.ndarray,
    zom_BKW: np.ndarray,
    gxi_BK: np.ndarray,
    gom_BKW: np.ndarray,
    *,
    tau_xi: float,
    tau_omega: float,
    max_offload: int,
    relaxation: str = "softmax",
) -> ExploredDecision:
    """Hard decision and relaxed vectors. `relaxation`: `softmax` (paper: ẑ_ξ is one K-way
    softmax, near one-hot on the first pick) or `relaxed_topk` (ẑ_ξ is the successive-softmax
    relaxation of the U-subset whose hard sample the top-U already is)."""
    pxi = zxi_BK.astype(np.float64) + gxi_BK
    pom = zom_BKW.astype(np.float64) + gom_BKW
    sel = top_u(pxi, max_offload)
    idx = np.where(sel, np.argmax(pom, axis=-1), 0)
    zxi = relaxed_top_k_np(pxi, max_offload, tau_xi) if relaxation == "relaxed_topk" else _softmax(pxi, tau_xi)
    return ExploredDecision(sel, idx, zxi, _softmax(pom, tau_omega))


def greedy_decision(zxi_BK: np.ndarray, zom_BKW: np.ndarray, max_offload: int) -> tuple[np.ndarray, np.ndarray]:
    sel = top_u(zxi_BK, max_offload)
    return sel, np.where(sel, np.argmax(zom_BKW, axis=-1), 0)


class ExplorationNoise:
    """The collector's noise, from one numpy generator, in a fixed order: at a decision slot
    g_ξ (B, K) then g_ω (B, K, W); then, every slot, ε (B,) for the heading."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def gumbel(self, shape: tuple[int, ...]) -> np.ndarray:
        return self.rng.gumbel(size=shape)

    def normal(self, size: int) -> np.ndarray:
        return self.rng.standard_normal(size)


# -- batched parts (collectors, evaluation) -------------------------------------------------------
@dataclass
class LearnedHeading:
    """HeadingPart over a UAV actor. explore=True adds N(0, noise_var) from its own stream."""

    actor: UAVActor
    noise_var: float = 0.0
    _rng: np.random.Generator = field(default_factory=lambda: stream(0, "learned_heading"), repr=False)

    def reset(self, seed: int) -> None:
        self._rng = stream(seed, "learned_heading")

    def heading(self, world: World, st: BatchState, *, explore: bool) -> np.ndarray:
        th = heading_mean(self.actor, uav_observation(world, st))
        if explore and self.noise_var > 0:
            th = th + math.sqrt(self.noise_var) * self._rng.standard_normal(st.batch)
        return to_action_heading(th, wrap=self.actor.residual)


@dataclass
class LearnedInference:
    """RouterPart and ExpertPart at once over an inference actor (pass the same object as both):
    `scores` runs the actor and keeps z_ω for `ratio_indices` of the same slot. explore=True adds
    Gumbel noise from its own stream."""

    actor: InferenceActor
    _rng: np.random.Generator = field(default_factory=lambda: stream(0, "learned_inference"), repr=False)
    _cache: tuple[int, int, np.ndarray] | None = field(default=None, repr=False)

    def reset(self, seed: int) -> None:
        self._rng = stream(seed, "learned_inference")
        self._cache = None

    def scores(self, world: World, st: BatchState, *, explore: bool) -> np.ndarray:
        zxi, zom = inference_logits(self.actor, observation(world, st))
        zxi64, zom64 = zxi.astype(np.float64), zom.astype(np.float64)
        if explore:
            zxi64 = zxi64 + self._rng.gumbel(size=zxi.shape)
            zom64 = zom64 + self._rng.gumbel(size=zom.shape)
        self._cache = (id(st), st.slot, zom64)
        return zxi64

    def ratio_indices(self, world: World, st: BatchState, selected_BK: np.ndarray, *, explore: bool) -> np.ndarray:
        if self._cache is None or self._cache[:2] != (id(st), st.slot):
            self.scores(world, st, explore=explore)
        assert self._cache is not None
        return np.where(selected_BK, np.argmax(self._cache[2], axis=-1), 0)


def learned_team(method: str, uav: UAVActor | None, inference: InferenceActor | None) -> TeamPolicy:
    """The team a trained `method` acts with: learned parts, plus FT's reference follower or GI's
    greedy router and max-feasible-ratio experts where the method prescribes them."""
    from agents.heuristics import GreedyEntropyRouter, MaxFeasibleRatio, ReferenceFollower

    heading: Any = ReferenceFollower() if method == "ft" else LearnedHeading(_need(uav, "uav actor"))
    if method == "gi":
        return ComposedTeam(heading, GreedyEntropyRouter(), MaxFeasibleRatio())
    inf = LearnedInference(_need(inference, "inference actor"))
    return ComposedTeam(heading, inf, inf)


def _need(x: Any, what: str) -> Any:
    if x is None:
        raise ValueError(f"this method needs a trained {what}")
    return x


# -- PettingZoo Agent adapters ---------------------------------------------------------------------
@dataclass
class DecisionStash:
    """What the router adapter decided this period, for the expert adapters (and for a collector
    that records the relaxed vectors)."""

    decision: ExploredDecision | None = None
    greedy_idx_K: np.ndarray | None = None


@dataclass
class RouterAgent:
    """`router`: observation o[n] → priority scores in [0, 1]^K whose top-U (ties to the lower
    index) is the learned selection. Runs the whole inference actor once and stashes the ratios
    for the expert adapters."""

    actor: InferenceActor | NumpyInference
    max_offload: int
    stash: DecisionStash
    noise: ExplorationNoise | None = None
    tau_xi: float = 1.0
    tau_omega: float = 1.0
    relaxation: str = "softmax"

    def act(self, observation: np.ndarray, *, explore: bool) -> np.ndarray:
        zxi, zom = inference_logits(self.actor, np.asarray(observation)[None])
        if explore:
            if self.noise is None:
                raise ValueError("RouterAgent: explore=True needs a noise source")
            d = explore_decision(
                zxi,
                zom,
                self.noise.gumbel(zxi.shape),
                self.noise.gumbel(zom.shape),
                tau_xi=self.tau_xi,
                tau_omega=self.tau_omega,
                max_offload=self.max_offload,
                relaxation=self.relaxation,
            )
            self.stash.decision, sel = d, d.selected_BK[0]
        else:
            sel, idx = greedy_decision(zxi, zom, self.max_offload)
            self.stash.decision, self.stash.greedy_idx_K = None, idx[0]
            sel = sel[0]
        # Scores encoding the selection exactly: selected GDs high, in index order (top-U of
        # these is the selection itself, whatever the tie rule).
        k = len(sel)
        return np.where(sel, 1.0 - np.arange(k) / (2 * k), 0.0).astype(np.float32)


@dataclass
class ExpertAgent:
    """`expert_k`: the ratio index the router's inference pass chose for GD k."""

    gd: int
    stash: DecisionStash

    def act(self, observation: np.ndarray, *, explore: bool) -> int:
        if explore and self.stash.decision is not None:
            return int(self.stash.decision.ratio_idx_BK[0, self.gd])
        if self.stash.greedy_idx_K is None:
            raise RuntimeError(f"expert_{self.gd} acted before the router")
        return int(self.stash.greedy_idx_K[self.gd])


@dataclass
class UAVAgent:
    """`uav`: UAV observation o ⊕ ξ ⊕ ω → heading Box([−π], [π])."""

    actor: UAVActor | NumpyUAVActor
    noise: ExplorationNoise | None = None
    noise_var: float = 0.0

    def act(self, observation: np.ndarray, *, explore: bool) -> np.ndarray:
        th = heading_mean(self.actor, np.asarray(observation)[None])
        if explore:
            if self.noise is None:
                raise ValueError("UAVAgent: explore=True needs a noise source")
            th = th + math.sqrt(self.noise_var) * self.noise.normal(1)
        return to_action_heading(th, wrap=self.actor.residual).astype(np.float32)


def learned_agents(
    uav: UAVActor | NumpyUAVActor,
    inference: InferenceActor | NumpyInference,
    *,
    num_gds: int,
    max_offload: int,
    noise: ExplorationNoise | None = None,
    tau_xi: float = 1.0,
    tau_omega: float = 1.0,
    noise_var: float = 0.0,
    relaxation: str = "softmax",
) -> tuple[dict[str, Any], DecisionStash]:
    """agent-id → Agent for the AEC env (all learned), and the stash the router fills."""
    stash = DecisionStash()
    agents: dict[str, Any] = {
        ROUTER: RouterAgent(inference, max_offload, stash, noise, tau_xi, tau_omega, relaxation),
        UAV: UAVAgent(uav, noise, noise_var),
    }
    for k in range(num_gds):
        agents[expert_name(k)] = ExpertAgent(k, stash)
    return agents, stash
