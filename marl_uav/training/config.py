"""The run config: scenario + trainer + evaluation, one typed, frozen, documented schema.

`TrainConfig` defaults are the paper's Table II (η_a = 1e-4, η_c = 1e-3, τ_a = τ_c = 1e-3,
τ_ξ[0] = τ_ω[0] = 0.5, σ²[0] = 0.1, κ = 0.995, batch 64 episodes, replay 1000 episodes, 5000
episodes, Adam, γ = 1). Values the paper leaves open are marked **(ours)** with the reason.
A method is a team (`train.team`, `agents.team_spec.TeamSpec`): which part drives the uav, the
router and the experts, which inference network and which critics. The paper's methods are the
presets `PRESETS` (also `configs/train/*.yaml`); `RunConfig.with_method(name)` applies one.

YAML files (`configs/default.yaml`, `configs/train/*.yaml`) hold values only; unknown keys are
errors naming the field; `--set train.episodes=50` overrides. Never mutate a config: use
`dataclasses.replace`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

from agents.team_spec import TeamSpec
from marl_uav.config import ScenarioConfig
from marl_uav.evaluation.config import EvalConfig
from marl_uav.schema import ConfigError, apply_overrides, check_finite, from_dict, read_yaml, to_dict

Method = Literal["hdrl_moe", "hdrl", "hdrl_ue", "ft", "gi", "decentralised"]
"""The paper's methods, in the order every table lists them: the one list of them (`METHODS`,
`PRESETS` and the reports follow it)."""
METHODS: tuple[Method, ...] = get_args(Method)


def _team(**parts: str) -> tuple[str, ...]:
    full = {
        "heading": "learned",
        "router": "learned",
        "experts": "learned",
        "inference_net": "moe",
        "critics": "unified",
        **parts,
    }
    return tuple(f"train.team.{k}={v}" for k, v in full.items())


PRESETS: dict[str, tuple[str, ...]] = {
    "hdrl_moe": _team(),
    "hdrl": _team(inference_net="monolithic"),
    "hdrl_ue": (*_team(), "scenario.observation.observe_entropy=false"),
    "ft": _team(heading="reference_follower"),
    "gi": _team(router="greedy_entropy", experts="max_feasible"),
    "decentralised": _team(critics="decentralised"),
}
"""The paper's methods as `--set` overrides of a run config (`with_method`; the same values as
`configs/train/<name>.yaml`): HDRL-MoE (all learned, MoE, unified critic), HDRL (monolithic
inference network), HDRL-UE (HDRL-MoE without the local entropies in the observation), FT (the
UAV follows the reference path), GI (learned trajectory, greedy-entropy router, max-feasible
experts), decentralised (one critic per agent group)."""


MAX_EPISODES = 100_000_000
"""The most training episodes a run may ask for (the paper trains 5,000)."""
MAX_HIDDEN = 8192
"""The widest hidden layer of any network (the paper's are 64 and 32)."""
MAX_THREADS = 256
"""The most torch threads `train.threads` may ask for (torch crashes far above the cores)."""
MAX_LR = 1000.0
"""The largest learning rate (beyond it the optimiser's float32 step overflows: torch raises
instead of the non-finite guard stopping the run)."""


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """HDRL-MoE trainer settings (paper Algorithm 1, Table II)."""

    team: TeamSpec = field(default_factory=TeamSpec)
    """Which part drives each agent group, the inference network and the critics (default: the
    all-learned HDRL-MoE team). The learned parts train; a team without one is evaluated as is."""
    episodes: int = 5000
    """Training episodes (paper: 5000)."""
    seed: int = 0
    """Training seed; spawned into named streams: `init` (network init), `explore` (Gumbel and
    heading noise while collecting), `actor_noise` (Gumbel noise of the actor loss), `replay`
    (mini-batch sampling), `episodes` (episode seeds, i.e. the data stream)."""

    # -- optimisation (Table II) ------------------------------------------------------------------
    lr_actor: float = 1e-4
    """η_a, Adam learning rate of every actor (UAV, gating, experts / monolithic)."""
    lr_critic: float = 1e-3
    """η_c, Adam learning rate of the critic(s)."""
    tau_actor: float = 1e-3
    """τ_a, soft-update coefficient of the target actors."""
    tau_critic: float = 1e-3
    """τ_c, soft-update coefficient of the target critic(s)."""
    gamma: float = 1.0
    """Discount of the critic target y = r + γ·Q'(o', â'). The paper's target has none (1.0)."""
    batch_episodes: int = 64
    """|E|, whole episodes per mini-batch (each contributes its N transitions)."""
    replay_episodes: int = 1000
    """|D|, FIFO replay capacity in whole episodes."""
    updates_per_episode: int = 1
    """Gradient updates after each collected episode (paper: 1)."""
    episodes_per_collect: int = 1
    """E: episodes collected in one batched sim rollout before their E·updates_per_episode
    updates. 1 is the paper's loop (collect one, update once); E > 1 amortises the per-slot
    Python overhead **(ours, speed knob)**: the E episodes share the policy parameters and the
    annealing value of the first of them, so it is slightly off-policy by up to E−1 updates."""
    warmup_episodes: int = 64
    """No update until the replay holds this many episodes **(ours)**: the paper does not say
    when updates start; sampling 64 episodes from fewer than 64 would repeat them."""
    grad_clip: float = 0.0
    """Global grad-norm clip per optimiser; 0 = off (paper: none)."""

    gating_gradient: Literal["relaxed", "straight_through"] = "relaxed"
    """How the gating network learns. `relaxed` (paper): only through ẑ_ξ in ã; the mask ξ of
    ξ ⊙ ẑ_ω is the stored hard ξ and carries no gradient. `straight_through` **(ours)**: the mask's
    forward value is still the stored hard ξ (experts stay exactly masked), but its gradient
    flows to the gating as if it were ẑ_ξ, so the gating also learns from what the critic says
    about activating each GD's expert block (measured: docs/results/trainer_settings.md). Needs
    a learned router (train.team.router=learned)."""

    # -- the update path -----------------------------------------------------------------------------
    update_path: Literal["ours", "paper"] = "ours"
    """Which composition of the update's steps trains the networks (`marl_uav.training.learner`,
    `PATHS`; docs/training.md, "The update path"). `paper`: Algorithm 1 as stated — one K-way
    Gumbel-softmax for ẑ_ξ, the stored ξ as the actor loss's and the target's expert mask, the
    critic on o[n] and θ as an angle, one-step targets y = r + γ·Q', the reward as it is, the
    deviation charged at its own slot, θ = π·tanh f(o) (`configs/train/paper_update.yaml`; bit
    for bit the paper-path runs in docs/results). `ours` (default): the same networks and
    losses with the paper's defects fixed and what the measurements added — the relaxed top-U,
    masks of joint actions that can occur, the period phase, reference offsets and a replay
    fingerprint in the critic input, period-aligned targets, the local-answer baseline, the
    deviation charged to the heading that causes it, (cos θ, sin θ), the residual UAV actor
    (starting on its duty path) and the critic-guided gating step. The switches that once chose
    each of these alone were retired (docs/choices.md); `retire_switches` reads a config that
    still holds them."""
    gating_step: float | None = None
    """**(ours)** Weight of the critic-guided gating step; None: the path's own (ours 1.0, paper
    0 = no step). At each decision state of the mini-batch the current critic names its best
    U-subset — the flat critic by scoring all C(K, U) candidates when ≤ `gating_candidates`, else
    the current top-U and random one-swap neighbours of it; the factorised critic exactly, as
    the top-U of its per-GD marginal values — and the gating is pulled toward it by
    cross-entropy, −Σ_{k∈S*} log softmax(z_ξ)_k. 0 turns it off (an ablation in
    docs/results/trainer_settings.md)."""
    router_update: Literal["actor_and_gating", "gating"] = "actor_and_gating"
    """**(ours)** What trains the router (z_ξ). `actor_and_gating`: the actor loss (∂Q/∂ẑ_ξ
    through the relaxed top-U) plus `gating_step` × the gating step. `gating`: the gating step
    alone — ẑ_ξ (and the expert mask) enter the actor loss detached; the experts and the UAV
    actor learn from it as before. With the factorised critic the gating target is Q's exact
    argmax, while ∂Q/∂ẑ_ξ is the critic's slope along an input it mostly sees near 0 / 1: at
    K = 32, U = 16 it was 24–36× the gating step's gradient on the logits, ranked the GDs like
    the marginal values only weakly (Spearman 0.14–0.32) and, in the seed that failed, opposed
    the gating step on the router's weights (cosine −0.36), so the router never learned the
    critic's ranking (docs/results/structured_learner.md). Needs a learned router and a gating
    step."""
    actor_gd_rows: int | None = None
    """**(ours, speed knob for large K)** Most per-GD rows (episodes × periods × K) the actor step
    works on: it runs on the first ⌊actor_gd_rows / (P·K)⌋ episodes (at least 1) of the
    mini-batch — a random subset, the mini-batch being a random draw — with its loss scaled by
    batch_episodes / that count, so it estimates the whole batch's. The critic step keeps the
    whole batch. None (default): the whole batch (bit for bit as before). The per-GD networks
    share their weights over the GDs, so at large K fewer episodes carry as many per-GD samples.
    768 (16 / 4 / 1 actor episodes at K = 4 / 16 / 64, chosen on validation) makes K = 64 0.45× as
    fast as K = 4 and a K = 4 run faster than the default path; where U is large use it with
    `router_update=gating` (docs/results/structured_reruns.md)."""
    gating_candidates: int = 64
    """Largest candidate set the flat critic's gating step scores per decision state **(ours)**."""
    gating_rows: int = 2048
    """Most critic evaluations (decision states × candidates) one flat-critic gating step makes
    **(ours, speed knob)**: it scores a random subset of the mini-batch's decision states (from the
    actor-noise stream) of at most gating_rows / candidates states, so its cost stays bounded
    (K = 4: 6 candidates × 341 of the 768 states; K = 64: 64 candidates × 32 states). The step
    is a cross-entropy pull toward the critic's best subset, so a few hundred states per update
    carry its signal (docs/choices.md)."""
    heading_residual_penalty: float | None = None
    """**(ours)** The residual UAV actor's (`update_path: ours`) actor-loss penalty: this weight
    times the mean squared turn δ (rad²) away from the duty path's direction, so the UAV leaves
    its duty only where the critic's gradient says that pays more. None: 0.05 (chosen on the
    validation split, docs/training.md); 0 = off. The paper's absolute head has no residual to
    penalise: setting it with `update_path: paper` is an error."""

    excursion_share: float = 0.0
    """**(ours)** Share of training chunks (episodes, with episodes_per_collect = 1) whose UAV flies
    an *excursion* instead of its actor: it heads for a point drawn uniformly over the area and
    circles over it (`agents.heuristics.FlyTo`, the flight references' hover family), the
    return rule bringing it home; the router and experts act and explore as usual, and the
    replay records the flight as flown. The critic then sees flights that an actor on its duty
    never flies (docs/results/flight_outlook.md). Drawn per chunk from the `excursion/<e0>`
    stream, so it leaves the other streams as they were. Needs a learned heading and the batched
    collector. 0 (default): off."""
    plan_grid: int = 5
    """**(ours)** With `team.heading: planned`: the hover lattice's points a side. The plans are
    the duty path, one probe per GD and the grid × grid hovers (`agents.flight_plans`)."""
    plan_explore: float = 0.5
    """**(ours)** With `team.heading: planned`: the share of the training episodes the flight
    planner spends on successive halving over the plans. Each round's episodes go round-robin
    over the live plans, then the better half by mean return stays. Later episodes fly the
    winner, so the router and experts finish training on the flight that is evaluated."""
    plan_eval_episodes: int = 100
    """**(ours)** With `team.heading: planned`: the training-split episodes each live plan is
    scored on at a halving round's end (the current team, without exploration, flying it;
    `marl_uav.training.flight_planning`)."""

    # -- exploration and annealing (Table II) -----------------------------------------------------
    tau_xi0: float = 0.5
    """τ_ξ[0], Gumbel-softmax temperature of the offload (gating) relaxation."""
    tau_omega0: float = 0.5
    """τ_ω[0], Gumbel-softmax temperature of the ratio (expert) relaxation."""
    heading_noise_var0: float = 0.1
    """σ²[0], variance of the Gaussian heading noise (rad²) while collecting."""
    decay: float = 0.995
    """κ: σ²[e] = κ^e σ²[0], τ[e] = κ^e τ[0] at episode e."""
    temperature_floor: float = 0.05
    """**(ours)** lower bound of the annealed Gumbel temperatures. κ^5000·0.5 ≈ 6e-12: the
    relaxed vectors become exact one-hots, the actor gradient through them vanishes (and 1/τ
    overflows float32), so learning of the inference actors would stop after ~1000 episodes.
    0.0 = the paper's unfloored schedule."""
    heading_noise_floor: float = 0.0
    """Lower bound of the annealed heading-noise variance σ²[e]; 0 = the paper's schedule."""

    # -- networks -----------------------------------------------------------------------------------
    actor_hidden: int = 64
    """Hidden width of every actor MLP (two hidden layers, ReLU) **(ours)**: the paper gives no
    sizes; 64 is enough for the ≤ 30-dim observations and keeps 5000 episodes fast."""
    expert_hidden: int = 32
    """Hidden width of each of the K expert MLPs **(ours)**: an expert maps o to |Ω| logits, a
    small sub-problem (the paper's point of the MoE split); 32 keeps K = 64 experts affordable
    (the grouped hidden layer costs B·P·K·h² per pass)."""
    critic_hidden: int = 64
    """Hidden width of the critic MLP(s) (two hidden layers, ReLU) **(ours)**: the paper gives no
    size; 64 is the faster of the widths measured (docs/results/trainer_settings.md)."""
    actor_arch: Literal["separate", "equivariant"] = "separate"
    """The MoE inference actor's architecture. `separate` (paper): a gating MLP and K separate
    expert MLPs, each on all of o[n]. `equivariant` **(ours, issue 21)**: the router's score and
    each GD's ratio logits from two networks shared over GDs, on the shared context (n/N, q) and
    the GD's own columns of o[n] (`agents.equivariant`); one set of weights runs at any K. Give
    it the GDs' rates and positions with `scenario.observation.extra_features=true`. Needs
    `inference_net: moe`."""
    critic_arch: Literal["flat", "factorised"] = "flat"
    """The critic's architecture. `flat` (paper): one MLP over [critic input, ã]. `factorised`
    **(ours, issue 21)**: Q = V(critic input, θ) + Σ_k g(context, θ, GD k's features, GD k's
    action) with one per-GD term g shared by all GDs, evaluated once per period
    (`marl_uav.training.factorised_critic`); its argmax over U-subsets is the exact top-U of
    per-GD marginal values, so the gating step scores every decision state at any K (no
    `gating_candidates` / `gating_rows`). Needs `critics: unified` and `critic_input: observation`."""
    expert_mask: Literal["none", "outlook"] = "none"
    """Which ratios the learned experts may choose. `none` (paper): any ratio in Ω. `outlook`
    **(ours, issue 21 item 5)**: only the ratios whose payload fits the GD's window on the duty
    path this period — o[n]'s outlook column (`scenario.observation.outlook`, causal: the duty
    is known, the flight to come is not); the others' logits are masked (never sampled, never
    chosen). Exact for a team that flies the duty path (FT); a flight that moves away from a GD
    can still make an allowed upload fail. Needs `actor_arch: equivariant`."""
    critic_gd_hidden: int = 32
    """Hidden width of the factorised critic's per-GD term g (two hidden layers) **(ours)**:
    narrow, as it runs on B·P·K rows."""
    critic_input: Literal["observation", "state"] = "observation"
    """What the critic sees beside ã: `observation` = the global o[n] (paper) or `state` = the
    sim's global state (o ⊕ ξ ⊕ ω ⊕ rates / r_max ⊕ delivered bits / D)."""
    threads: int = 1
    """torch intra-op threads; 1 is the fastest measured for these small MLPs
    (docs/results/trainer_settings.md). Results are reproducible only for the same value: more
    threads split torch's sums differently (docs/training.md); 0 = torch's default, which
    depends on the machine's core count."""

    # -- constraint ---------------------------------------------------------------------------------
    constraint: Literal["fixed", "lagrangian"] = "fixed"
    """`fixed`: λ = scenario.reward.deviation_weight throughout (paper). `lagrangian`: λ starts
    there and follows dual ascent λ ← max(0, λ + lagrange_lr·(d_dev − d_max)/d_max) once per
    collected episode (d_dev of that episode; the mean over E episodes when E > 1), so the user
    states only scenario.reward.d_max_m."""
    lagrange_lr: float = 0.05
    """Dual ascent step size on the normalised violation (d_dev − d_max)/d_max **(ours)**."""
    lagrange_max: float = 100.0
    """Upper clamp of λ in the Lagrangian mode (keeps the critic's reward scale bounded)."""

    # -- collection path, bookkeeping ---------------------------------------------------------------
    collector: Literal["batched", "aec"] = "batched"
    """`batched`: roll out through the pure numpy simulator (fast). `aec`: drive the PettingZoo
    AEC env with `Agent` adapters, one episode at a time (needs episodes_per_collect = 1); it
    trains bit-identically to `batched` (tested), only slower."""
    checkpoint_every: int = 500
    """Write a checkpoint every this many episodes (and at the end); 0 = only at the end."""
    log_every: int = 1
    """Write a CSV log row every this many episodes."""
    diagnostics_every: int = 50
    """Recompute the learning diagnostics (`marl_uav.training.diagnostics`: the critic's ranking
    of candidate selections, the gating's agreement with greedy-entropy, its logit spread) on a
    fixed set of decision states every this many episodes; rows in between repeat the last
    value. 0 = off. They read no training stream, so they change no result."""
    tensorboard: bool = True
    """Also log to TensorBoard when `torch.utils.tensorboard` is importable."""

    def __post_init__(self) -> None:
        check_finite(self, "train")

        def pos(name: str, allow_zero: bool = False) -> None:
            v = getattr(self, name)
            if v < 0 or (v == 0 and not allow_zero):
                raise ConfigError(f"train.{name}: must be {'>= 0' if allow_zero else '> 0'}, got {v}")

        for name in (
            "episodes",
            "lr_actor",
            "lr_critic",
            "batch_episodes",
            "replay_episodes",
            "episodes_per_collect",
            "tau_xi0",
            "tau_omega0",
            "actor_hidden",
            "expert_hidden",
            "critic_hidden",
            "critic_gd_hidden",
            "log_every",
        ):
            pos(name)
        for name in (
            "updates_per_episode",
            "warmup_episodes",
            "grad_clip",
            "heading_noise_var0",
            "temperature_floor",
            "heading_noise_floor",
            "checkpoint_every",
            "diagnostics_every",
            "threads",
            "lagrange_lr",
            "lagrange_max",
            "seed",
        ):
            pos(name, allow_zero=True)
        for name, most in (
            ("episodes", MAX_EPISODES),
            ("actor_hidden", MAX_HIDDEN),
            ("expert_hidden", MAX_HIDDEN),
            ("critic_hidden", MAX_HIDDEN),
            ("threads", MAX_THREADS),
            ("lr_actor", MAX_LR),
            ("lr_critic", MAX_LR),
        ):
            if getattr(self, name) > most:
                raise ConfigError(f"train.{name}: {getattr(self, name)} exceeds the documented maximum {most}")
        if self.gating_step is not None and self.gating_step < 0:
            raise ConfigError(f"train.gating_step: must be >= 0, got {self.gating_step}")
        if not 0.0 <= self.excursion_share <= 1.0:
            raise ConfigError(f"train.excursion_share: must lie in [0, 1], got {self.excursion_share}")
        if self.excursion_share > 0 and not self.team.learns_heading:
            raise ConfigError(
                "train.excursion_share: replaces a learned heading's episodes; "
                f"the team's heading is {self.team.heading}"
            )
        if self.excursion_share > 0 and self.collector != "batched":
            raise ConfigError(
                "train.excursion_share: excursions are flown by the batched collector; set train.collector=batched"
            )
        if self.plan_grid < 1:
            raise ConfigError(f"train.plan_grid: must be >= 1 (hover points a side), got {self.plan_grid}")
        if self.plan_eval_episodes < 1:
            raise ConfigError(f"train.plan_eval_episodes: must be >= 1, got {self.plan_eval_episodes}")
        if not 0.0 < self.plan_explore <= 1.0:
            raise ConfigError(f"train.plan_explore: must lie in (0, 1], got {self.plan_explore}")
        if self.team.plans_heading and self.episodes_per_collect != 1:
            raise ConfigError(
                "train.team.heading: planned flies the live plans round-robin, one episode each; "
                f"set train.episodes_per_collect=1, got {self.episodes_per_collect}"
            )
        if self.team.plans_heading and self.collector != "batched":
            raise ConfigError(
                "train.team.heading: planned declares its flight plan to the batched collector; "
                "set train.collector=batched"
            )
        if self.actor_gd_rows is not None and self.actor_gd_rows < 1:
            raise ConfigError(f"train.actor_gd_rows: must be >= 1 (or null: the whole batch), got {self.actor_gd_rows}")
        if self.heading_residual_penalty is not None and self.heading_residual_penalty < 0:
            raise ConfigError(f"train.heading_residual_penalty: must be >= 0, got {self.heading_residual_penalty}")
        gating = self.gating_step if self.gating_step is not None else PATH_DEFAULTS[self.update_path][0]
        if self.router_update == "gating" and (gating <= 0 or not self.team.learns_router):
            raise ConfigError(
                "train.router_update: gating trains the router by the gating step alone; it needs a "
                f"gating step (train.gating_step {gating} on the {self.update_path} path) and a learned router "
                f"(train.team.router={self.team.router})"
            )
        if self.heading_residual_penalty is not None and self.update_path == "paper":
            raise ConfigError(
                "train.heading_residual_penalty: the paper's update path has an absolute heading head, no "
                "residual to penalise; unset it (null) or use train.update_path=ours"
            )
        if self.gating_candidates < 2:
            raise ConfigError(f"train.gating_candidates: must be >= 2, got {self.gating_candidates}")
        if self.gating_rows < self.gating_candidates:
            raise ConfigError(
                f"train.gating_rows: {self.gating_rows} is below train.gating_candidates {self.gating_candidates}"
            )
        for name in ("tau_actor", "tau_critic"):
            v = getattr(self, name)
            if not 0 < v <= 1:
                raise ConfigError(f"train.{name}: must lie in (0, 1], got {v}")
        if not 0 < self.decay <= 1:
            raise ConfigError(f"train.decay: κ must lie in (0, 1], got {self.decay}")
        if not 0 <= self.gamma <= 1:
            raise ConfigError(f"train.gamma: must lie in [0, 1], got {self.gamma}")
        if self.batch_episodes > self.replay_episodes:
            raise ConfigError(
                f"train.batch_episodes: {self.batch_episodes} exceeds train.replay_episodes {self.replay_episodes}"
            )
        if self.gating_gradient == "straight_through" and not self.team.learns_router:
            raise ConfigError(
                "train.gating_gradient: straight_through trains the gating network, but train.team.router="
                f"{self.team.router} is a heuristic; use gating_gradient=relaxed or router=learned"
            )
        fact = self.critic_arch == "factorised"
        for bad, message in (  # what the factorised critic needs
            (
                fact and self.team.critics != "unified",
                f"factorised is one unified critic; got train.team.critics={self.team.critics}",
            ),
            (
                fact and self.critic_input != "observation",
                f"factorised reads per-GD features off o[n]; got train.critic_input={self.critic_input}",
            ),
        ):
            if bad:
                raise ConfigError(f"train.critic_arch: {message}")
        if self.expert_mask != "none" and self.actor_arch != "equivariant":
            raise ConfigError(
                f"train.expert_mask: {self.expert_mask} masks the equivariant experts; "
                f"got train.actor_arch={self.actor_arch}"
            )
        if self.actor_arch == "equivariant" and self.team.inference_net != "moe":
            raise ConfigError(
                f"train.actor_arch: equivariant is an MoE actor; got train.team.inference_net={self.team.inference_net}"
            )
        if self.collector == "aec" and self.episodes_per_collect != 1:
            raise ConfigError("train.collector: aec collects one episode at a time; set train.episodes_per_collect=1")

    # Derived from the team, never stored twice (the learner builds its networks from these).
    @property
    def learns_heading(self) -> bool:
        return self.team.learns_heading

    @property
    def learns_inference(self) -> bool:
        return self.team.learns_inference

    @property
    def monolithic(self) -> bool:
        return self.team.inference_net == "monolithic"

    @property
    def decentralised_critics(self) -> bool:
        return self.team.critics == "decentralised"

    def temperatures(self, episode: int) -> tuple[float, float, float]:
        """(τ_ξ, τ_ω, σ²) at `episode` (0-based): κ^e times the initial values, floored."""
        f = self.decay**episode
        return (
            max(self.tau_xi0 * f, self.temperature_floor),
            max(self.tau_omega0 * f, self.temperature_floor),
            max(self.heading_noise_var0 * f, self.heading_noise_floor),
        )


@dataclass(frozen=True, kw_only=True)
class RunSection:
    """What `marl-uav run` does around training."""

    methods: tuple[Method, ...] = ("hdrl_moe", "ft", "gi")
    """Presets (`PRESETS`) trained (same budget, same seed) and compared by `marl-uav run`; the
    first one's trajectory is plotted against the reference path."""

    def __post_init__(self) -> None:
        if not self.methods:
            raise ConfigError("run.methods: name at least one method")
        if len(set(self.methods)) != len(self.methods):
            raise ConfigError(f"run.methods: duplicates in {list(self.methods)}")


@dataclass(frozen=True, kw_only=True)
class RunConfig:
    """Everything a training run needs; saved resolved as `config.yaml` in every run directory."""

    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    """The scenario (paper §V-A defaults); `scenario.data.split` is the training split."""
    train: TrainConfig = field(default_factory=TrainConfig)
    """The trainer: the team (`train.team`), Table II's hyper-parameters, the collection path."""
    eval: EvalConfig = field(default_factory=EvalConfig)
    """The fixed test episodes every method and bound is evaluated on."""
    run: RunSection = field(default_factory=RunSection)
    """What `marl-uav run` trains and compares."""

    def __post_init__(self) -> None:
        if self.train.team.plans_heading:
            plans = 1 + self.scenario.gds.count + self.train.plan_grid**2
            rounds = math.ceil(math.log2(plans))
            explore = int(self.train.plan_explore * self.train.episodes)
            if explore // rounds < plans:
                raise ConfigError(
                    f"train.plan_explore: {explore} exploration episodes over {rounds} halving rounds give the first "
                    f"round fewer episodes than its {plans} flight plans; raise train.plan_explore or train.episodes, "
                    "or lower train.plan_grid"
                )
        if self.train.expert_mask == "outlook" and not self.scenario.observation.outlook:
            raise ConfigError(
                "train.expert_mask: outlook reads o[n]'s outlook columns; set scenario.observation.outlook=true"
            )

    def with_method(self, method: str) -> RunConfig:
        """This config with the preset `method`'s team (and, for hdrl_ue, its observation)."""
        if method not in PRESETS:
            raise ConfigError(f"method: {method!r} is not one of {list(PRESETS)}")
        return from_dict(RunConfig, apply_overrides(to_dict(self), list(PRESETS[method])))

    @property
    def method(self) -> str:
        """The preset this config trains (`hdrl_ue` before `hdrl_moe`: without the entropies an
        HDRL-MoE team is HDRL-UE), else `team:` and the team's fields that differ from HDRL-MoE."""
        for name in ("hdrl_ue", *(m for m in METHODS if m != "hdrl_ue")):
            try:
                if self.with_method(name) == self:
                    return name
            except ConfigError:  # a preset this config's other settings rule out
                continue
        return f"team:{self.train.team.describe()}"


LEGACY_HINT = (
    "train.method was replaced by train.team: use --config configs/train/<method>.yaml or "
    "--set train.team.<part>=… (`marl-uav config train.team` lists the parts)"
)


RETIRED_SWITCHES: dict[str, tuple[Any, Any]] = {
    "relaxation": ("softmax", "relaxed_topk"),
    "consistent_decisions": (False, True),
    "critic_phase": (False, True),
    "critic_reference": (False, True),
    "critic_fingerprint": (False, True),
    "deviation_timing": ("slot", "next"),
    "critic_target": ("one_step", "period"),
    "reward_baseline": ("none", "local"),
    "heading_encoding": ("angle", "unit"),
    "heading_head": ("absolute", "residual"),
}
"""The retired update-path switches: name → (the paper's value, ours). Each run was one of the
two compositions (`train.update_path`); the mixtures were never reported (docs/choices.md)."""
PATH_DEFAULTS: dict[str, tuple[float, float | None]] = {"paper": (0.0, None), "ours": (1.0, 0.05)}
"""Each path's own (gating_step, heading_residual_penalty): what `null` means for it (the
learner's `UpdatePath`; a config saved with the retired switches spells them out)."""


def retire_switches(data: dict[str, Any], where: str) -> dict[str, Any]:
    """`data` (a run config's dict) with the retired update-path switches read as the
    `train.update_path` they spell: all at the paper's values (a switch not given takes its old
    default, ours) → `paper`, all at ours → `ours`; any mixture is a `ConfigError` naming the
    switches. The path's own `gating_step` / `heading_residual_penalty`, which such a config
    spells out, become null (the same run); a paper-path config's penalty is dropped: the
    paper's absolute head never read it."""
    train = data.get("train")
    if not isinstance(train, dict) or not set(train) & set(RETIRED_SWITCHES):
        return data
    given = {k: train.get(k, ours) for k, (_, ours) in RETIRED_SWITCHES.items()}
    rest = {k: v for k, v in train.items() if k not in RETIRED_SWITCHES}
    for path, col in (("paper", 0), ("ours", 1)):
        if all(given[k] == v[col] for k, v in RETIRED_SWITCHES.items()):
            if rest.get("update_path", path) != path:
                raise ConfigError(f"{where}: train.update_path={rest['update_path']} contradicts its retired switches")
            rest["update_path"] = path
            if rest.get("gating_step") == PATH_DEFAULTS[path][0]:
                rest.pop("gating_step")  # the path's own weight, as today's null spells it
            if path == "paper" or rest.get("heading_residual_penalty") == PATH_DEFAULTS[path][1]:
                rest.pop("heading_residual_penalty", None)
            return {**data, "train": rest}
    odd = [f"{k}={train[k]}" for k, (_, ours) in RETIRED_SWITCHES.items() if k in train and train[k] != ours]
    raise ConfigError(
        f"{where}: train.{', train.'.join(odd)} is not one update path (the paper's or ours); those switches "
        "were retired (docs/choices.md): set train.update_path=paper (all of the paper's) or leave it at ours"
    )


def load_run_config(path: str | Path | None = None, overrides: list[str] | None = None) -> RunConfig:
    """Load a run YAML (values only; sections `scenario`, `train`, `eval`, `run`) with
    `--set section.key=value` overrides. path=None: the paper's defaults."""
    raw = read_yaml(path) if path is not None else {}
    scenario_keys = {f.name for f in dataclasses.fields(ScenarioConfig)}
    run_keys = {f.name for f in dataclasses.fields(RunConfig)}
    if path is not None and raw and set(raw) <= scenario_keys and not set(raw) & run_keys:
        raise ConfigError(
            f"{path}: this is a scenario file (sections {', '.join(sorted(map(str, raw)))}), not a run config; "
            f"a run config holds it under `scenario:` (see configs/tradeoff.yaml), and `marl-uav scenario` / "
            f"`marl-uav bounds` take it as it is with --config"
        )
    data = apply_overrides(raw, overrides or [])
    if isinstance(data.get("train"), dict) and "method" in data["train"]:
        raise ConfigError(f"{path or '--set'}: {LEGACY_HINT}")
    return from_dict(RunConfig, retire_switches(data, str(path or "--set")))


def upgrade_saved_config(data: dict[str, Any], where: str) -> dict[str, Any]:
    """A run directory's saved config as today's schema: the retired update-path switches become
    `train.update_path` (`retire_switches`); one written before the team spec holds
    `train.method`, which becomes that preset's team (and, for hdrl_ue, its observation)."""
    data = retire_switches(data, where)
    train = data.get("train")
    if not isinstance(train, dict) or "method" not in train:
        return data
    method = train["method"]
    if method not in PRESETS:
        raise ConfigError(f"{where}: train.method {method!r} is not one of {list(PRESETS)}; {LEGACY_HINT}")
    old = {**data, "train": {k: v for k, v in train.items() if k != "method"}}
    if "team" in train:
        raise ConfigError(f"{where}: holds both train.method and train.team; delete train.method")
    return apply_overrides(old, list(PRESETS[method]))
