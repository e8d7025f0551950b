"""The team spec: which part drives each agent group (`uav`, `router`, `expert_k`).

A method is a choice of parts, not a name interpreted in several places: every paper method and
every ablation is one `TeamSpec` (the paper's methods are the presets of
`marl_uav.training.config.PRESETS`). `agents.team.build_team` turns a spec into the parts that act;
nothing else maps part names to classes. Values only (it lives in the run config as `train.team`).

Your own part: a group may name a class by import path, `pkg.mod:Class`, with constructor keyword
arguments in `<group>_kwargs`::

    train:
      team:
        router: my_pkg.routers:WindowRouter   # a RouterPart: .scores(world, st, *, explore)
        router_kwargs: {window: 3}

The class is imported only if the user trusts it (`agents.trust`: `--trust-parts`, a path typed
in `--set`, `allowed_parts([...])`, a class passed in code, an installed `marl_uav.parts` entry
point; a config file or run directory alone never imports code), and then imported and checked
when the config is read (`ConfigError`, one line: the module
or class not found, a class without the group's method — `heading` / `scores` /
`ratio_indices` — or keyword arguments its constructor does not take); `agents.team.build_team`
constructs it with the kwargs, so the saved run config reloads it. The module must be importable
where the run is trained and evaluated (installed, or on `PYTHONPATH`). The learned groups train
beside it like beside a heuristic part (the critic sees its decisions as one-hots).
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any, Literal, get_args

from agents.trust import allow_parts, check_trusted
from marl_uav.schema import ConfigError

Heading = Literal["learned", "reference_follower", "serve_selected", "random", "planned"]
Router = Literal["learned", "greedy_entropy", "random"]
Experts = Literal["learned", "max_feasible", "fixed_max", "random"]
InferenceNet = Literal["moe", "monolithic"]
CriticKind = Literal["unified", "decentralised"]


@dataclass(frozen=True, kw_only=True)
class TeamSpec:
    """Which part drives each agent group; at least one learned part means the team trains."""

    heading: Heading | str = "learned"
    """The `uav` agent: `learned` (the UAV actor π_UAV), `reference_follower` (FT: heads for the
    next reference checkpoint), `serve_selected` (a flying baseline: toward the selected GDs while
    their window is open, else the duty path), `random` (uniform headings, seeded per episode),
    `planned` (ours: a flight plan — the duty, a GD probe or a hover point — chosen on the
    training returns by the run's `agents.flight_planner.FlightPlanner`; `train.plan_grid`,
    `train.plan_explore`)."""
    router: Router | str = "learned"
    """The `router` agent: `learned` (the gating network, top-U of its logits), `greedy_entropy`
    (GI: the U GDs with the highest local entropy), `random` (a uniform random U-subset)."""
    experts: Experts | str = "learned"
    """The `expert_k` agents: `learned` (the K expert networks), `max_feasible` (GI: the largest ω
    the current rate supports over the window), `fixed_max` (always the largest ω), `random`
    (uniform ratio indices)."""
    heading_kwargs: dict[str, Any] = field(default_factory=dict)
    """Constructor keyword arguments of an import-path `heading` part (`pkg.mod:Class`); empty otherwise."""
    router_kwargs: dict[str, Any] = field(default_factory=dict)
    """Constructor keyword arguments of an import-path `router` part; empty otherwise."""
    experts_kwargs: dict[str, Any] = field(default_factory=dict)
    """Constructor keyword arguments of an import-path `experts` part; empty otherwise."""
    inference_net: InferenceNet = "moe"
    """The network of the learned router / experts: `moe` (gating + K grouped experts, the
    experts' gradients masked by the selection ξ) or `monolithic` (HDRL: one network emitting all
    offload and ratio logits, no mask; it is the router and the experts at once, so it needs
    router = experts = learned)."""
    critics: CriticKind = "unified"
    """`unified` (one critic Q(o, ã) over the joint action, the paper) or `decentralised` (one
    critic per agent group — uav sees θ, router ẑ_ξ, experts ξ ⊙ ẑ_ω)."""

    def __post_init__(self) -> None:
        for group in GROUPS:
            check_part(group, getattr(self, group), getattr(self, f"{group}_kwargs"))
        if self.inference_net == "monolithic" and not (self.router == "learned" and self.experts == "learned"):
            raise ConfigError(
                "train.team.inference_net: monolithic is one network for the router and the experts at once; "
                f"it needs train.team.router=learned and train.team.experts=learned (got router={self.router}, "
                f"experts={self.experts}); use inference_net=moe to learn only one of them"
            )

    @property
    def learns_heading(self) -> bool:
        return self.heading == "learned"

    @property
    def plans_heading(self) -> bool:
        """The heading is a flight plan chosen in training (`planned`)."""
        return self.heading == "planned"

    @property
    def learns_router(self) -> bool:
        return self.router == "learned"

    @property
    def learns_experts(self) -> bool:
        return self.experts == "learned"

    @property
    def learns_inference(self) -> bool:
        """An inference network exists: the router, the experts, or both are learned."""
        return self.learns_router or self.learns_experts

    @property
    def learns_anything(self) -> bool:
        return self.learns_heading or self.learns_inference

    @property
    def user_parts(self) -> tuple[str, ...]:
        """The groups driven by an import-path part (`pkg.mod:Class`)."""
        return tuple(g for g in GROUPS if is_import_path(getattr(self, g)))

    def __hash__(self) -> int:  # the kwargs are dicts: hash their items
        return hash(tuple((f.name, _freeze(getattr(self, f.name))) for f in fields(self)))

    def describe(self) -> str:
        """`heading=…,router=…,…` of the fields that differ from the all-learned HDRL-MoE team."""
        default = TeamSpec()
        diff = [
            f"{f.name}={getattr(self, f.name)}"
            for f in fields(self)
            if getattr(self, f.name) != getattr(default, f.name) and not f.name.endswith("_kwargs")
        ]
        return ",".join(diff) or "hdrl_moe"


GROUPS = ("heading", "router", "experts")
"""The agent groups a team spec assigns a part to."""
BUILTIN: dict[str, tuple[str, ...]] = {
    "heading": get_args(Heading),
    "router": get_args(Router),
    "experts": get_args(Experts),
}
"""The part names each group takes besides an import path."""
PROTOCOL = {
    "heading": ("HeadingPart", "heading"),
    "router": ("RouterPart", "scores"),
    "experts": ("ExpertPart", "ratio_indices"),
}
"""Each group's part protocol (`agents.base`) and the method that defines it."""


def is_import_path(name: str) -> bool:
    return ":" in name


def _freeze(v: Any) -> Any:
    if isinstance(v, Mapping):
        return tuple(sorted((str(k), _freeze(x)) for k, x in v.items()))
    if isinstance(v, (list, tuple)):
        return tuple(_freeze(x) for x in v)
    return v


def part_class(group: str, path: str) -> type:
    """The class an import path `pkg.mod:Class` names for `group`, checked against the group's
    part protocol; `ConfigError` (one line) if it cannot be imported or is not such a part."""
    where = f"train.team.{group}"
    module_name, _, qualname = path.partition(":")
    if not module_name or not qualname:
        raise ConfigError(f"{where}: {path!r} is not an import path; expected 'pkg.module:Class'")
    check_trusted(where, path)  # before the import: a config file never chooses code to run
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        raise ConfigError(
            f"{where}: cannot import {path!r}: module {exc.name!r} not found (install it or put its directory on "
            "PYTHONPATH)"
        ) from None
    except Exception as exc:  # the user's module raised while importing
        raise ConfigError(f"{where}: importing module {module_name!r} failed: {type(exc).__name__}: {exc}") from None
    obj: Any = module
    for attr in qualname.split("."):
        obj = getattr(obj, attr, None)
        if obj is None:
            raise ConfigError(f"{where}: module {module_name!r} has no {qualname!r}")
    protocol, method = PROTOCOL[group]
    if not isinstance(obj, type):
        raise ConfigError(f"{where}: {path!r} is a {type(obj).__name__}, not a class; expected a {protocol} class")
    if not callable(getattr(obj, method, None)):
        raise ConfigError(
            f"{where}: {path!r} is not a {protocol}: it has no method {method}() (agents.base.{protocol})"
        )
    return obj


def check_part(group: str, name: Any, kwargs: Any) -> None:
    """One group's part: a built-in name (no kwargs) or an import path whose class exists, follows
    the group's protocol and takes `kwargs`."""
    where = f"train.team.{group}"
    if not isinstance(kwargs, Mapping) or not all(isinstance(k, str) for k in kwargs):
        raise ConfigError(f"{where}_kwargs: expected a mapping of keyword arguments, got {kwargs!r}")
    if not isinstance(name, str) or not is_import_path(name):
        if name not in BUILTIN[group]:
            raise ConfigError(
                f"{where}: {name!r} is not one of {list(BUILTIN[group])} nor an import path 'pkg.module:Class'"
            )
        if kwargs:
            raise ConfigError(f"{where}_kwargs: only an import-path part takes kwargs; {group}={name} takes none")
        return
    cls = part_class(group, name)
    try:
        inspect.signature(cls).bind(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{where}_kwargs: {name}({', '.join(kwargs)}) does not fit its constructor: {exc}") from None
    except ValueError:  # no introspectable signature (a C class): the constructor call will say
        pass


def make_part(group: str, name: str, kwargs: Mapping[str, Any]) -> Any:
    """An import-path part, constructed with its kwargs (`check_part` has vetted both)."""
    cls = part_class(group, name)
    try:
        return cls(**dict(kwargs))
    except TypeError as exc:
        raise ConfigError(f"train.team.{group}_kwargs: constructing {name} failed: {exc}") from None


PartRef = type | str | tuple[type | str, Mapping[str, Any]]
"""A part for `with_parts`: its class (or import path), or (class, constructor kwargs)."""


def with_parts(spec: TeamSpec, parts: Mapping[str, PartRef]) -> TeamSpec:
    """`spec` with some groups driven by the given part classes (`train(cfg, out, parts=…)`).
    A class is recorded by its import path, so it must be defined at a module's top level in an
    importable module (not in a function, not in `__main__`): the saved run reloads it."""
    unknown = [g for g in parts if g not in GROUPS]
    if unknown:
        raise ConfigError(f"parts: unknown group(s) {unknown}; expected some of {list(GROUPS)}")
    changes: dict[str, Any] = {}
    for group, ref in parts.items():
        cls, kwargs = ref if isinstance(ref, tuple) else (ref, {})
        if isinstance(cls, str):
            path = cls
        elif isinstance(cls, type):
            if "<locals>" in cls.__qualname__ or cls.__module__ == "__main__":
                where = "inside a function" if "<locals>" in cls.__qualname__ else "in __main__"
                raise ConfigError(
                    f"parts[{group!r}]: {cls.__qualname__} is defined {where}; the run records parts by import path, "
                    "so define it at the top level of an importable module"
                )
            path = f"{cls.__module__}:{cls.__qualname__}"
            allow_parts([path])  # handed over in code, so imported already: its run reloads it here
        else:
            raise ConfigError(
                f"parts[{group!r}]: expected a part class, an import path or (class, kwargs), got {type(cls).__name__}"
            )
        changes[group], changes[f"{group}_kwargs"] = path, dict(kwargs)
    return replace(spec, **changes)
