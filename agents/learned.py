"""Learned actors as batched parts, and the exploring acting rule.

Learned parts read only the simulator's observation vectors (`sim.observation`,
`sim.uav_observation`), never privileged state. The exploration rule (paper §IV-C) lives here,
once; `agents.team.TeamParts` applies it for the trainer's batched collector and its AEC agents:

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

import numpy as np
import torch

from agents.networks import InferenceActor, NumpyInference, NumpyUAVActor, UAVActor
from marl_uav.sim.observe import observation, uav_observation
from marl_uav.sim.offload import top_u
from marl_uav.sim.rng import stream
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
    """numpy spelling of `marl_uav.hdrl.relax.relaxed_top_k` (successive softmax; the collector's
    relaxed ẑ_ξ where the run's `Policy.relaxation` is `relaxed_topk`: our update path), float64."""
    s = np.asarray(scores, dtype=np.float64)
    alpha = np.zeros_like(s)
    out = np.zeros_like(s)
    tiny = np.finfo(np.float32).tiny  # the torch spelling's clamp (float32 learner)
    for _ in range(k):
        s = s + np.log(np.maximum(1.0 - alpha, tiny))
        alpha = _softmax(s, tau)
        out = out + alpha
    return out


@dataclass(frozen=True)
class Exploration:
    """Annealed exploration settings of one collection: (τ_ξ, τ_ω, σ²)."""

    tau_xi: float
    tau_omega: float
    noise_var: float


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


def explore_selection(
    zxi_BK: np.ndarray, gxi_BK: np.ndarray, *, tau_xi: float, max_offload: int, relaxation: str = "softmax"
) -> tuple[np.ndarray, np.ndarray]:
    """A learned router's exploring selection: (top-U of z_ξ + g_ξ, relaxed ẑ_ξ). `relaxation`:
    `softmax` (paper: one K-way softmax, near one-hot on the first pick) or `relaxed_topk` (the
    successive-softmax relaxation of the U-subset whose hard sample the top-U already is)."""
    pxi = zxi_BK.astype(np.float64) + gxi_BK
    if relaxation == "relaxed_topk":
        return top_u(pxi, max_offload), relaxed_top_k_np(pxi, max_offload, tau_xi)
    return top_u(pxi, max_offload), _softmax(pxi, tau_xi)


def explore_ratios(
    zom_BKW: np.ndarray, gom_BKW: np.ndarray, selected_BK: np.ndarray, *, tau_omega: float
) -> tuple[np.ndarray, np.ndarray]:
    """Learned experts' exploring ratios: (argmax of z_ω + g_ω where selected, else 0; relaxed ẑ_ω
    of every GD)."""
    pom = zom_BKW.astype(np.float64) + gom_BKW
    return np.where(selected_BK, np.argmax(pom, axis=-1), 0), _softmax(pom, tau_omega)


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
    """Learned router and experts together (`explore_selection` then `explore_ratios`)."""
    sel, zxi = explore_selection(zxi_BK, gxi_BK, tau_xi=tau_xi, max_offload=max_offload, relaxation=relaxation)
    idx, zom = explore_ratios(zom_BKW, gom_BKW, sel, tau_omega=tau_omega)
    return ExploredDecision(sel, idx, zxi, zom)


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
