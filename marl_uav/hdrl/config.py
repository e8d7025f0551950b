"""The trainer's settings, `TrainConfig`, in typed parts: the team and seven frozen sections.

    train:
      team       which part drives each agent group (`agents.team_spec.TeamSpec`)
      loop       the run: episodes, seed, threads, collection, checkpoints, logs
      optim      Table II's optimisation: learning rates, soft updates, γ, batch, replay
      explore    Table II's exploration and its annealing, and the flight excursions
      update     the update path (the paper's or ours) and the router's gating step
      nets       the networks: widths and architectures, what the critic reads
      plan       the flight planner of a `planned` heading
      objective  the deviation constraint: fixed λ (paper) or Lagrangian

Defaults are the paper's Table II (η_a = 1e-4, η_c = 1e-3, τ_a = τ_c = 1e-3, τ_ξ[0] = τ_ω[0] =
0.5, σ²[0] = 0.1, κ = 0.995, batch 64 episodes, replay 1000 episodes, 5000 episodes, Adam,
γ = 1). Values the paper leaves open are marked **(ours)** with the reason; what they measured
is in docs/results, not here.

Every field name is unique across the parts, so `train.<field>` (the short form, the only form
before the parts) names the same key as `train.<part>.<field>`: `canonical_train_key` maps one
to the other, and a run directory's `config.yaml` is written in the full form. A rule between
fields of one part lives in that part's `__post_init__`; a rule across parts in
`TrainConfig.__post_init__`. Each mode is tested by one property (`NetsConfig.reads_state`,
`UpdateConfig.paper_path`, …): nothing else compares the mode's string.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

from agents.team_spec import TeamSpec
from marl_uav.schema import ConfigError, check_finite, unknown_keys_message

MAX_EPISODES = 100_000_000
"""The most training episodes a run may ask for (the paper trains 5,000)."""
MAX_HIDDEN = 8192
"""The widest hidden layer of any network (the paper's are 64 and 32)."""
MAX_THREADS = 256
"""The most torch threads `train.loop.threads` may ask for (torch crashes far above the cores)."""
MAX_LR = 1000.0
"""The largest learning rate (beyond it the optimiser's float32 step overflows: torch raises
instead of the non-finite guard stopping the run)."""

PATH_DEFAULTS: dict[str, tuple[float, float | None]] = {"paper": (0.0, None), "ours": (1.0, 0.05)}
"""Each update path's own (gating_step, heading_residual_penalty): what `null` means for it."""


def _positive(part: str, obj: Any, names: tuple[str, ...], *, allow_zero: bool = False) -> None:
    for name in names:
        v = getattr(obj, name)
        if v < 0 or (v == 0 and not allow_zero):
            raise ConfigError(f"train.{part}.{name}: must be {'>= 0' if allow_zero else '> 0'}, got {v}")


def _at_most(part: str, obj: Any, limits: tuple[tuple[str, float], ...]) -> None:
    for name, most in limits:
        if getattr(obj, name) > most:
            raise ConfigError(f"train.{part}.{name}: {getattr(obj, name)} exceeds the documented maximum {most}")


@dataclass(frozen=True, kw_only=True)
class LoopConfig:
    """The run around the algorithm: how long, which seed, how episodes are collected, what is
    written."""

    episodes: int = 5000
    """Training episodes (paper: 5000)."""
    seed: int = 0
    """Training seed; spawned into named streams: `init` (network init), `explore` (Gumbel and
    heading noise while collecting), `actor_noise` (Gumbel noise of the actor loss), `replay`
    (mini-batch sampling), `episodes` (episode seeds, i.e. the data stream)."""
    threads: int = 1
    """torch intra-op threads (1 suits these small MLPs: docs/results/trainer_settings.md).
    Results are reproducible only for the same value: more threads split torch's sums
    differently (docs/training.md); 0 = torch's default, which depends on the machine."""
    collector: Literal["batched", "aec"] = "batched"
    """`batched`: roll out through the pure numpy simulator (fast). `aec`: drive the PettingZoo
    AEC env with `Agent` adapters, one episode at a time (needs episodes_per_collect = 1); it
    trains bit-identically to `batched` (tested), only slower."""
    episodes_per_collect: int = 1
    """E: episodes collected in one batched sim rollout before their E·updates_per_episode
    updates. 1 is the paper's loop (collect one, update once); E > 1 amortises the per-slot
    Python overhead **(ours, speed knob)**: the E episodes share the policy parameters and the
    annealing value of the first of them, so it is off-policy by up to E−1 updates."""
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
        check_finite(self, "train.loop")
        _positive("loop", self, ("episodes", "episodes_per_collect", "log_every"))
        _positive("loop", self, ("checkpoint_every", "diagnostics_every", "threads", "seed"), allow_zero=True)
        _at_most("loop", self, (("episodes", MAX_EPISODES), ("threads", MAX_THREADS)))
        if self.aec and self.episodes_per_collect != 1:
            raise ConfigError(
                "train.loop.collector: aec collects one episode at a time; set train.loop.episodes_per_collect=1"
            )

    @property
    def aec(self) -> bool:
        """Episodes are collected through the PettingZoo AEC env (else the batched sim)."""
        return self.collector == "aec"


@dataclass(frozen=True, kw_only=True)
class OptimConfig:
    """Table II's optimisation: Adam, soft target updates, the discount, the mini-batch, the replay."""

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
    warmup_episodes: int = 64
    """No update until the replay holds this many episodes **(ours)**: the paper does not say
    when updates start; sampling 64 episodes from fewer than 64 would repeat them."""
    grad_clip: float = 0.0
    """Global grad-norm clip per optimiser; 0 = off (paper: none)."""

    def __post_init__(self) -> None:
        check_finite(self, "train.optim")
        _positive("optim", self, ("lr_actor", "lr_critic", "batch_episodes", "replay_episodes"))
        _positive("optim", self, ("updates_per_episode", "warmup_episodes", "grad_clip"), allow_zero=True)
        _at_most("optim", self, (("lr_actor", MAX_LR), ("lr_critic", MAX_LR)))
        for name in ("tau_actor", "tau_critic"):
            v = getattr(self, name)
            if not 0 < v <= 1:
                raise ConfigError(f"train.optim.{name}: must lie in (0, 1], got {v}")
        if not 0 <= self.gamma <= 1:
            raise ConfigError(f"train.optim.gamma: must lie in [0, 1], got {self.gamma}")
        if self.batch_episodes > self.replay_episodes:
            raise ConfigError(
                f"train.optim.batch_episodes: {self.batch_episodes} exceeds train.optim.replay_episodes "
                f"{self.replay_episodes}"
            )


@dataclass(frozen=True, kw_only=True)
class ExploreConfig:
    """Table II's exploration noise and its annealing, and the excursions (ours)."""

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
    overflows float32), so learning of the inference actors would stop early.
    0.0 = the paper's unfloored schedule."""
    heading_noise_floor: float = 0.0
    """Lower bound of the annealed heading-noise variance σ²[e]; 0 = the paper's schedule."""
    excursion_share: float = 0.0
    """**(ours)** Share of training chunks whose UAV flies an *excursion* instead of its actor: it
    heads for a point drawn uniformly over the area and circles over it (`agents.heuristics.FlyTo`,
    the flight references' hover family), the return rule bringing it home; the router and
    experts act and explore as usual, and the replay records the flight as flown, so the critic
    sees flights that an actor on its duty never flies. Drawn per chunk from the
    `excursion/<e0>` stream, so it leaves the other streams as they were. Needs a learned
    heading and the batched collector. 0 (default): off."""

    def __post_init__(self) -> None:
        check_finite(self, "train.explore")
        _positive("explore", self, ("tau_xi0", "tau_omega0"))
        _positive("explore", self, ("heading_noise_var0", "temperature_floor", "heading_noise_floor"), allow_zero=True)
        if not 0 < self.decay <= 1:
            raise ConfigError(f"train.explore.decay: κ must lie in (0, 1], got {self.decay}")
        if not 0.0 <= self.excursion_share <= 1.0:
            raise ConfigError(f"train.explore.excursion_share: must lie in [0, 1], got {self.excursion_share}")

    def temperatures(self, episode: int) -> tuple[float, float, float]:
        """(τ_ξ, τ_ω, σ²) at `episode` (0-based): κ^e times the initial values, floored."""
        f = self.decay**episode
        return (
            max(self.tau_xi0 * f, self.temperature_floor),
            max(self.tau_omega0 * f, self.temperature_floor),
            max(self.heading_noise_var0 * f, self.heading_noise_floor),
        )


@dataclass(frozen=True, kw_only=True)
class UpdateConfig:
    """Which composition of the update's steps trains the networks, and how the router learns."""

    update_path: Literal["ours", "paper"] = "ours"
    """Which composition of the update's steps trains the networks (`marl_uav.hdrl.paths`,
    `PATHS`; docs/training.md, "The update path"). `paper`: Algorithm 1 as stated — one K-way
    Gumbel-softmax for ẑ_ξ, the stored ξ as the actor loss's and the target's expert mask, the
    critic on o[n] and θ as an angle, one-step targets y = r + γ·Q', the reward as it is, the
    deviation charged at its own slot, θ = π·tanh f(o) (`configs/train/paper_update.yaml`).
    `ours` (default): the same networks and losses with the paper's defects fixed — the relaxed
    top-U, masks of joint actions that can occur, the period phase, reference offsets and a
    replay fingerprint in the critic input, period-aligned targets, the local-answer baseline,
    the deviation charged to the heading that causes it, (cos θ, sin θ), the residual UAV actor
    (starting on its duty path) and the critic-guided gating step. The switches that once chose
    each of these alone were retired (docs/choices.md); `retire_switches` reads a config that
    still holds them."""
    gating_step: float | None = None
    """**(ours)** Weight of the critic-guided gating step; None: the path's own (ours 1.0, paper
    0 = no step). At each decision state of the mini-batch the current critic names its best
    U-subset — the flat critic by scoring all C(K, U) candidates when ≤ `gating_candidates`, else
    the current top-U and random one-swap neighbours of it; the factorised critic exactly, as
    the top-U of its per-GD marginal values — and the gating is pulled toward it by
    cross-entropy, −Σ_{k∈S*} log softmax(z_ξ)_k. 0 turns it off."""
    router_update: Literal["actor_and_gating", "gating"] = "actor_and_gating"
    """**(ours)** What trains the router (z_ξ). `actor_and_gating`: the actor loss (∂Q/∂ẑ_ξ
    through the relaxed top-U) plus `gating_step` × the gating step. `gating`: the gating step
    alone — ẑ_ξ (and the expert mask) enter the actor loss detached; the experts and the UAV
    actor learn from it as before. Why it exists: with the factorised critic the gating target
    is Q's exact argmax, while ∂Q/∂ẑ_ξ is the critic's slope along an input it mostly sees near
    0 / 1, which at large U can outweigh and oppose the gating step (measured:
    docs/results/structured_learner.md). Needs a learned router and a gating step."""
    gating_gradient: Literal["relaxed", "straight_through"] = "relaxed"
    """How the gating network learns. `relaxed` (paper): only through ẑ_ξ in ã; the mask ξ of
    ξ ⊙ ẑ_ω is the stored hard ξ and carries no gradient. `straight_through` **(ours)**: the mask's
    forward value is still the hard ξ (experts stay exactly masked), but its gradient flows to
    the gating as if it were ẑ_ξ, so the gating also learns from what the critic says about
    activating each GD's expert block. Needs a learned router."""
    actor_gd_rows: int | None = None
    """**(ours, speed knob for large K)** Most per-GD rows (episodes × periods × K) the actor step
    works on: it runs on the first ⌊actor_gd_rows / (P·K)⌋ episodes (at least 1) of the
    mini-batch — a random subset, the mini-batch being a random draw — with its loss scaled by
    batch_episodes / that count, so it estimates the whole batch's. The critic step keeps the
    whole batch. None (default): the whole batch. The per-GD networks share their weights over
    the GDs, so at large K fewer episodes carry as many per-GD samples (the value used and its
    cost: docs/results/structured_reruns.md)."""
    gating_candidates: int = 64
    """Largest candidate set the flat critic's gating step scores per decision state **(ours)**."""
    gating_rows: int = 2048
    """Most critic evaluations (decision states × candidates) one flat-critic gating step makes
    **(ours, speed knob)**: it scores a random subset of the mini-batch's decision states (from the
    actor-noise stream) of at most gating_rows / candidates states, so its cost stays bounded.
    The step is a cross-entropy pull toward the critic's best subset, so a few hundred states
    per update carry its signal (docs/choices.md)."""
    heading_residual_penalty: float | None = None
    """**(ours)** The residual UAV actor's (`update_path: ours`) actor-loss penalty: this weight
    times the mean squared turn δ (rad²) away from the duty path's direction, so the UAV leaves
    its duty only where the critic's gradient says that pays more. None: the path's own (0.05,
    chosen on the validation split, docs/training.md); 0 = off. The paper's absolute head has no
    residual to penalise: setting it with `update_path: paper` is an error."""

    def __post_init__(self) -> None:
        check_finite(self, "train.update")
        if self.gating_step is not None and self.gating_step < 0:
            raise ConfigError(f"train.update.gating_step: must be >= 0, got {self.gating_step}")
        if self.actor_gd_rows is not None and self.actor_gd_rows < 1:
            raise ConfigError(
                f"train.update.actor_gd_rows: must be >= 1 (or null: the whole batch), got {self.actor_gd_rows}"
            )
        if self.heading_residual_penalty is not None and self.heading_residual_penalty < 0:
            raise ConfigError(
                f"train.update.heading_residual_penalty: must be >= 0, got {self.heading_residual_penalty}"
            )
        if self.heading_residual_penalty is not None and self.paper_path:
            raise ConfigError(
                "train.update.heading_residual_penalty: the paper's update path has an absolute heading head, no "
                "residual to penalise; unset it (null) or use train.update.update_path=ours"
            )
        if self.gating_candidates < 2:
            raise ConfigError(f"train.update.gating_candidates: must be >= 2, got {self.gating_candidates}")
        if self.gating_rows < self.gating_candidates:
            raise ConfigError(
                f"train.update.gating_rows: {self.gating_rows} is below train.update.gating_candidates "
                f"{self.gating_candidates}"
            )

    @property
    def paper_path(self) -> bool:
        """The paper's update path (Algorithm 1 as stated), else ours."""
        return self.update_path == "paper"

    @property
    def gating_weight(self) -> float:
        """The gating step's weight: `gating_step`, or the path's own where it is null."""
        return self.gating_step if self.gating_step is not None else PATH_DEFAULTS[self.update_path][0]

    @property
    def residual_penalty(self) -> float:
        """The residual head's penalty: `heading_residual_penalty`, or the path's own where null."""
        if self.heading_residual_penalty is not None:
            return self.heading_residual_penalty
        return PATH_DEFAULTS[self.update_path][1] or 0.0

    @property
    def router_by_gating_alone(self) -> bool:
        """The router learns from the gating step alone (`router_update: gating`)."""
        return self.router_update == "gating"

    @property
    def straight_through(self) -> bool:
        """The expert mask's gradient also reaches the gating (`gating_gradient: straight_through`)."""
        return self.gating_gradient == "straight_through"


@dataclass(frozen=True, kw_only=True)
class NetsConfig:
    """The networks: their widths (the paper gives none), their architectures, what the critic reads."""

    actor_hidden: int = 64
    """Hidden width of every actor MLP (two hidden layers, ReLU) **(ours)**: the paper gives no
    sizes; 64 is enough for the ≤ 30-dim observations and keeps 5000 episodes fast."""
    expert_hidden: int = 32
    """Hidden width of each of the K expert MLPs **(ours)**: an expert maps o to |Ω| logits, a
    small sub-problem (the paper's point of the MoE split); 32 keeps K = 64 experts affordable
    (the grouped hidden layer costs B·P·K·h² per pass)."""
    critic_hidden: int = 64
    """Hidden width of the critic MLP(s) (two hidden layers, ReLU) **(ours)**: the paper gives no
    size (widths compared: docs/results/trainer_settings.md)."""
    critic_gd_hidden: int = 32
    """Hidden width of the factorised critic's per-GD term g (two hidden layers) **(ours)**:
    narrow, as it runs on B·P·K rows."""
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
    (`marl_uav.hdrl.factorised_critic`); its argmax over U-subsets is the exact top-U of per-GD
    marginal values, so the gating step scores every decision state at any K (no
    `gating_candidates` / `gating_rows`). Needs `critics: unified` and `critic_input: observation`."""
    expert_mask: Literal["none", "outlook"] = "none"
    """Which ratios the learned experts may choose. `none` (paper): any ratio in Ω. `outlook`
    **(ours, issue 21 item 5)**: only the ratios whose payload fits the GD's window on the duty
    path this period — o[n]'s outlook column (`scenario.observation.outlook`, causal: the duty
    is known, the flight to come is not); the others' logits are masked (never sampled, never
    chosen). Exact for a team that flies the duty path (FT); a flight that moves away from a GD
    can still make an allowed upload fail. Needs `actor_arch: equivariant`."""
    critic_input: Literal["observation", "state"] = "observation"
    """What the critic sees beside ã: `observation` = the global o[n] (paper) or `state` = the
    sim's global state (o ⊕ ξ ⊕ ω ⊕ rates / r_max ⊕ delivered bits / D)."""

    def __post_init__(self) -> None:
        check_finite(self, "train.nets")
        _positive("nets", self, ("actor_hidden", "expert_hidden", "critic_hidden", "critic_gd_hidden"))
        _at_most(
            "nets", self, (("actor_hidden", MAX_HIDDEN), ("expert_hidden", MAX_HIDDEN), ("critic_hidden", MAX_HIDDEN))
        )
        if self.factorised and self.reads_state:
            raise ConfigError(
                "train.nets.critic_arch: factorised reads per-GD features off o[n]; "
                f"got train.nets.critic_input={self.critic_input}"
            )
        if self.masks_by_outlook and not self.equivariant:
            raise ConfigError(
                f"train.nets.expert_mask: {self.expert_mask} masks the equivariant experts; "
                f"got train.nets.actor_arch={self.actor_arch}"
            )

    @property
    def reads_state(self) -> bool:
        """The critic reads the sim's global state (`critic_input: state`), else o[n]."""
        return self.critic_input == "state"

    @property
    def factorised(self) -> bool:
        """The per-GD factorised critic (`critic_arch: factorised`), else the flat one."""
        return self.critic_arch == "factorised"

    @property
    def equivariant(self) -> bool:
        """The GD-equivariant MoE actor (`actor_arch: equivariant`), else separate experts."""
        return self.actor_arch == "equivariant"

    @property
    def masks_by_outlook(self) -> bool:
        """The experts choose only the ratios that fit the duty path's window (`expert_mask: outlook`)."""
        return self.expert_mask == "outlook"


@dataclass(frozen=True, kw_only=True)
class PlanConfig:
    """The flight planner of `team.heading: planned` (`agents.flight_plans`)."""

    plan_grid: int = 5
    """**(ours)** The hover lattice's points a side. The plans are the duty path, one probe per GD
    and the grid × grid hovers."""
    plan_explore: float = 0.5
    """**(ours)** The share of the training episodes the flight planner spends on successive
    halving over the plans. Each round's episodes go round-robin over the live plans, then the
    better half by mean return stays. Later episodes fly the winner, so the router and experts
    finish training on the flight that is evaluated."""
    plan_eval_episodes: int = 100
    """**(ours)** The training-split episodes each live plan is scored on at a halving round's end
    (the current team, without exploration, flying it; `marl_uav.training.flight_planning`)."""

    def __post_init__(self) -> None:
        check_finite(self, "train.plan")
        if self.plan_grid < 1:
            raise ConfigError(f"train.plan.plan_grid: must be >= 1 (hover points a side), got {self.plan_grid}")
        if self.plan_eval_episodes < 1:
            raise ConfigError(f"train.plan.plan_eval_episodes: must be >= 1, got {self.plan_eval_episodes}")
        if not 0.0 < self.plan_explore <= 1.0:
            raise ConfigError(f"train.plan.plan_explore: must lie in (0, 1], got {self.plan_explore}")


@dataclass(frozen=True, kw_only=True)
class ObjectiveConfig:
    """How the deviation constraint enters the reward r = r_inf − λ·dev."""

    constraint: Literal["fixed", "lagrangian"] = "fixed"
    """`fixed`: λ = scenario.reward.deviation_weight throughout (paper). `lagrangian`: λ starts
    there and follows dual ascent λ ← max(0, λ + lagrange_lr·(d_dev − d_max)/d_max) once per
    collected episode (d_dev of that episode; the mean over E episodes when E > 1), so the user
    states only scenario.reward.d_max_m."""
    lagrange_lr: float = 0.05
    """Dual ascent step size on the normalised violation (d_dev − d_max)/d_max **(ours)**."""
    lagrange_max: float = 100.0
    """Upper clamp of λ in the Lagrangian mode (keeps the critic's reward scale bounded)."""

    def __post_init__(self) -> None:
        check_finite(self, "train.objective")
        _positive("objective", self, ("lagrange_lr", "lagrange_max"), allow_zero=True)

    @property
    def lagrangian(self) -> bool:
        """λ follows dual ascent (`constraint: lagrangian`), else it is fixed."""
        return self.constraint == "lagrangian"


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """HDRL-MoE trainer settings (paper Algorithm 1, Table II), in parts."""

    team: TeamSpec = field(default_factory=TeamSpec)
    """Which part drives each agent group, the inference network and the critics (default: the
    all-learned HDRL-MoE team). The learned parts train; a team without one is evaluated as is."""
    loop: LoopConfig = field(default_factory=LoopConfig)
    """The run: episodes, seed, threads, collection, checkpoints, logs."""
    optim: OptimConfig = field(default_factory=OptimConfig)
    """Table II's optimisation: learning rates, soft updates, γ, mini-batch, replay."""
    explore: ExploreConfig = field(default_factory=ExploreConfig)
    """Table II's exploration noise and annealing; the excursions (ours)."""
    update: UpdateConfig = field(default_factory=UpdateConfig)
    """The update path (the paper's or ours) and how the router learns."""
    nets: NetsConfig = field(default_factory=NetsConfig)
    """The networks' widths and architectures, and what the critic reads."""
    plan: PlanConfig = field(default_factory=PlanConfig)
    """The flight planner of a `planned` heading."""
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)
    """The deviation constraint: a fixed λ (paper) or the Lagrangian."""

    def __post_init__(self) -> None:
        check_finite(self, "train")
        team, up = self.team, self.update
        rules = (
            (
                self.explore.excursion_share > 0 and not team.learns_heading,
                "train.explore.excursion_share: replaces a learned heading's episodes; "
                f"the team's heading is {team.heading}",
            ),
            (
                self.explore.excursion_share > 0 and self.loop.aec,
                "train.explore.excursion_share: excursions are flown by the batched collector; "
                "set train.loop.collector=batched",
            ),
            (
                team.plans_heading and self.loop.episodes_per_collect != 1,
                "train.team.heading: planned flies the live plans round-robin, one episode each; "
                f"set train.loop.episodes_per_collect=1, got {self.loop.episodes_per_collect}",
            ),
            (
                team.plans_heading and self.loop.aec,
                "train.team.heading: planned declares its flight plan to the batched collector; "
                "set train.loop.collector=batched",
            ),
            (
                up.router_by_gating_alone and (up.gating_weight <= 0 or not team.learns_router),
                "train.update.router_update: gating trains the router by the gating step alone; it needs a "
                f"gating step (train.update.gating_step {up.gating_weight} on the {up.update_path} path) and a "
                f"learned router (train.team.router={team.router})",
            ),
            (
                up.straight_through and not team.learns_router,
                "train.update.gating_gradient: straight_through trains the gating network, but train.team.router="
                f"{team.router} is a heuristic; use gating_gradient=relaxed or router=learned",
            ),
            (
                self.nets.factorised and team.critics != "unified",
                f"train.nets.critic_arch: factorised is one unified critic; got train.team.critics={team.critics}",
            ),
            (
                self.nets.equivariant and team.inference_net != "moe",
                "train.nets.actor_arch: equivariant is an MoE actor; "
                f"got train.team.inference_net={team.inference_net}",
            ),
        )
        for bad, message in rules:
            if bad:
                raise ConfigError(message)

    # Derived from the team, never stored twice (the learner builds its networks from these).
    @property
    def monolithic(self) -> bool:
        return self.team.inference_net == "monolithic"

    @property
    def decentralised_critics(self) -> bool:
        return self.team.critics == "decentralised"


PARTS: dict[str, type] = {
    "loop": LoopConfig,
    "optim": OptimConfig,
    "explore": ExploreConfig,
    "update": UpdateConfig,
    "nets": NetsConfig,
    "plan": PlanConfig,
    "objective": ObjectiveConfig,
}
"""The sections of `train` beside the team, by name (`TrainConfig`'s fields, in order)."""
FIELD_PART: dict[str, str] = {f.name: part for part, cls in PARTS.items() for f in dataclasses.fields(cls)}
"""Each part's field → its part: every field name is unique across the parts (tested), so the
short form `train.<field>` names one key."""


def canonical_train_key(path: list[str]) -> list[str]:
    """A dotted key's parts in the full form: `train.episodes` → `train.loop.episodes`; any other
    key (the full form, another section's) as it is."""
    if len(path) >= 2 and path[0] == "train" and path[1] in FIELD_PART:
        return ["train", FIELD_PART[path[1]], *path[1:]]
    return list(path)


def canonical_override(text: str) -> str:
    """A `--set key=value` with its key in the full form (`canonical_train_key`); a text without
    `=` as it is (the override parser names what is wrong with it)."""
    if "=" not in text:
        return text
    key, value = text.split("=", 1)
    path = [p.strip() for p in key.split(".")]
    full = canonical_train_key(path)
    return text if full == path else ".".join(full) + "=" + value


def nest_train(data: dict[str, Any], where: str) -> dict[str, Any]:
    """A run config's dict with its `train` section's short-form keys moved into their parts
    (`{"episodes": 9}` → `{"loop": {"episodes": 9}}`; a copy). A key given in both forms is a
    `ConfigError` naming it."""
    train = data.get("train")
    if not isinstance(train, dict) or not set(train) & set(FIELD_PART):
        return data
    out: dict[str, Any] = {k: v for k, v in train.items() if k not in FIELD_PART}
    for key in (k for k in train if k in FIELD_PART):
        part = FIELD_PART[key]
        section = out.get(part, {})
        if not isinstance(section, dict):
            raise ConfigError(f"{where}: train.{part} is a section, got {section!r}")
        if key in section:
            raise ConfigError(f"{where}: train.{key} and train.{part}.{key} name one key; give it once")
        out[part] = {**section, key: train[key]}
    return {**data, "train": out}


def check_train_keys(train: dict[str, Any], allowed: set[str]) -> None:
    """Unknown keys of a `train` mapping (in the full form, beside `allowed` others) are one
    `ConfigError` suggesting the nearest key in either form (`train.episods` → `train.episodes`)."""
    known = {"team", *PARTS}
    unknown = sorted(str(k) for k in train if k not in known and k not in allowed)
    if not unknown:
        return
    msg = unknown_keys_message("TrainConfig", unknown, sorted({*known, *FIELD_PART}), "train")
    if ";" in msg:  # nothing near: name the sections, not every field
        msg = msg.split(";", 1)[0] + (
            f"; TrainConfig accepts: {', '.join(sorted(known))} (or a part's field by its name: "
            "`marl-uav config train`)"
        )
    raise ConfigError(msg)
