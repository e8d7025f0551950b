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

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from agents.team_spec import TeamSpec
from marl_uav.config import ScenarioConfig
from marl_uav.evaluation.config import EvalConfig
from marl_uav.schema import ConfigError, apply_overrides, check_finite, from_dict, read_yaml, to_dict

Method = Literal["hdrl_moe", "hdrl", "hdrl_ue", "ft", "gi", "decentralised"]
METHODS: tuple[str, ...] = ("hdrl_moe", "hdrl", "hdrl_ue", "ft", "gi", "decentralised")


def _team(**parts: str) -> tuple[str, ...]:
    full = {"heading": "learned", "router": "learned", "experts": "learned", "inference_net": "moe",
            "critics": "unified", **parts}  # fmt: skip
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
            "threads",
            "lagrange_lr",
            "lagrange_max",
            "seed",
        ):
            pos(name, allow_zero=True)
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

    def with_method(self, method: str) -> RunConfig:
        """This config with the preset `method`'s team (and, for hdrl_ue, its observation)."""
        if method not in PRESETS:
            raise ConfigError(f"method: {method!r} is not one of {list(PRESETS)}")
        return from_dict(RunConfig, apply_overrides(to_dict(self), list(PRESETS[method])))

    @property
    def method(self) -> str:
        """The preset this config trains (`hdrl_ue` before `hdrl_moe`: without the entropies an
        HDRL-MoE team is HDRL-UE), else `team:` and the team's fields that differ from HDRL-MoE."""
        for name in ("hdrl_ue", "hdrl_moe", "hdrl", "ft", "gi", "decentralised"):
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


def load_run_config(path: str | Path | None = None, overrides: list[str] | None = None) -> RunConfig:
    """Load a run YAML (values only; sections `scenario`, `train`, `eval`, `run`) with
    `--set section.key=value` overrides. path=None: the paper's defaults."""
    data = apply_overrides(read_yaml(path) if path is not None else {}, overrides or [])
    if isinstance(data.get("train"), dict) and "method" in data["train"]:
        raise ConfigError(f"{path or '--set'}: {LEGACY_HINT}")
    return from_dict(RunConfig, data)


def upgrade_saved_config(data: dict[str, Any], where: str) -> dict[str, Any]:
    """A run directory's saved config as today's schema: one written before the team spec holds
    `train.method`, which becomes that preset's team (and, for hdrl_ue, its observation)."""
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
