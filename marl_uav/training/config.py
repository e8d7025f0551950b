"""The run config: scenario + trainer + evaluation, one typed, frozen, documented schema.

The trainer's section is `marl_uav.hdrl.config.TrainConfig` (the team and seven typed parts,
the paper's Table II by default). A method is a team (`train.team`, `agents.team_spec.TeamSpec`):
which part drives the uav, the router and the experts, which inference network and which
critics. The paper's methods are the presets `PRESETS` (also `configs/train/*.yaml`);
`RunConfig.with_method(name)` applies one.

YAML files (`configs/default.yaml`, `configs/train/*.yaml`) hold values only; unknown keys are
errors naming the field; `--set train.loop.episodes=50` (or the short form `train.episodes=50`,
`marl_uav.hdrl.config.canonical_train_key`) overrides. Never mutate a config: use
`dataclasses.replace`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, get_args

from marl_uav.config import ScenarioConfig
from marl_uav.evaluation.config import EvalConfig
from marl_uav.hdrl.config import PATH_DEFAULTS, TrainConfig, canonical_override, check_train_keys, nest_train
from marl_uav.schema import ConfigError, apply_overrides, from_dict, read_yaml, to_dict

Method = Literal["hdrl_moe", "hdrl", "hdrl_ue", "ft", "gi", "decentralised"]
"""The paper's methods, in the order the presets and the §V figures list them: the one list of them (`METHODS`,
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
        t = self.train
        if t.team.plans_heading:
            plans = 1 + self.scenario.gds.count + t.plan.plan_grid**2
            rounds = math.ceil(math.log2(plans))
            explore = int(t.plan.plan_explore * t.loop.episodes)
            if explore // rounds < plans:
                raise ConfigError(
                    f"train.plan.plan_explore: {explore} exploration episodes over {rounds} halving rounds give the "
                    f"first round fewer episodes than its {plans} flight plans; raise train.plan.plan_explore or "
                    "train.loop.episodes, or lower train.plan.plan_grid"
                )
        if t.nets.masks_by_outlook and not self.scenario.observation.outlook:
            raise ConfigError(
                "train.nets.expert_mask: outlook reads o[n]'s outlook columns; set scenario.observation.outlook=true"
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
two compositions (`train.update.update_path`); the mixtures were never reported (docs/choices.md)."""


def retire_switches(data: dict[str, Any], where: str) -> dict[str, Any]:
    """`data` (a run config's dict, `train` in the full form: `nest_train`) with the retired
    update-path switches read as the `train.update.update_path` they spell: all at the paper's
    values (a switch not given takes its old default, ours) → `paper`, all at ours → `ours`; any
    mixture is a `ConfigError` naming the switches. The path's own `gating_step` /
    `heading_residual_penalty`, which such a config spells out, become null (the same run); a
    paper-path config's penalty is dropped: the paper's absolute head never read it."""
    train = data.get("train")
    if not isinstance(train, dict) or not set(train) & set(RETIRED_SWITCHES):
        return data
    given = {k: train.get(k, ours) for k, (_, ours) in RETIRED_SWITCHES.items()}
    rest = {k: v for k, v in train.items() if k not in RETIRED_SWITCHES}
    update = dict(rest.get("update") or {})
    for path, col in (("paper", 0), ("ours", 1)):
        if all(given[k] == v[col] for k, v in RETIRED_SWITCHES.items()):
            if update.get("update_path", path) != path:
                raise ConfigError(
                    f"{where}: train.update.update_path={update['update_path']} contradicts its retired switches"
                )
            update["update_path"] = path
            if update.get("gating_step") == PATH_DEFAULTS[path][0]:
                update.pop("gating_step")  # the path's own weight, as today's null spells it
            if path == "paper" or update.get("heading_residual_penalty") == PATH_DEFAULTS[path][1]:
                update.pop("heading_residual_penalty", None)
            return {**data, "train": {**rest, "update": update}}
    odd = [f"{k}={train[k]}" for k, (_, ours) in RETIRED_SWITCHES.items() if k in train and train[k] != ours]
    raise ConfigError(
        f"{where}: train.{', train.'.join(odd)} is not one update path (the paper's or ours); those switches "
        "were retired (docs/choices.md): set train.update.update_path=paper (all of the paper's) or leave it at ours"
    )


def load_run_config(path: str | Path | None = None, overrides: list[str] | None = None) -> RunConfig:
    """Load a run YAML (values only; sections `scenario`, `train`, `eval`, `run`) with
    `--set section.key=value` overrides. path=None: the paper's defaults. `train`'s keys may be
    given in the short form (`train.episodes`) in the file and in the overrides alike: each is
    read as its full form (`train.loop.episodes`) before the overrides apply, so an override
    wins over the file whichever form either uses."""
    raw = read_yaml(path) if path is not None else {}
    scenario_keys = {f.name for f in dataclasses.fields(ScenarioConfig)}
    run_keys = {f.name for f in dataclasses.fields(RunConfig)}
    if path is not None and raw and set(raw) <= scenario_keys and not set(raw) & run_keys:
        raise ConfigError(
            f"{path}: this is a scenario file (sections {', '.join(sorted(map(str, raw)))}), not a run config; "
            f"a run config holds it under `scenario:` (see configs/tradeoff.yaml), and `marl-uav scenario` / "
            f"`marl-uav bounds` take it as it is with --config"
        )
    where = str(path or "--set")
    data = apply_overrides(nest_train(raw, where), [canonical_override(o) for o in overrides or []])
    if isinstance(data.get("train"), dict) and "method" in data["train"]:
        raise ConfigError(f"{where}: {LEGACY_HINT}")
    if isinstance(data.get("train"), dict):
        check_train_keys(data["train"], set(RETIRED_SWITCHES))
    return from_dict(RunConfig, retire_switches(data, where))


def upgrade_saved_config(data: dict[str, Any], where: str) -> dict[str, Any]:
    """A run directory's saved config as today's schema: the retired update-path switches become
    `train.update_path` (`retire_switches`); one written before the team spec holds
    `train.method`, which becomes that preset's team (and, for hdrl_ue, its observation); one
    written before the trainer's parts holds `train`'s fields flat (`nest_train`)."""
    data = retire_switches(nest_train(data, where), where)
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
