"""One episode of the simulator (B = 1) with the per-slot caches the env adapters share.

The AEC, parallel and joint envs all drive an `Episode`: it owns the `World`, the sim's
`BatchState` and the last `SlotResult`, computes each slot's observation vectors once, and keeps
the info record of the last slot. It holds no physics: every transition is `marl_uav.sim`'s
`decide` / `advance`.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np

from marl_uav.config import ScenarioConfig, load_scenario, scenario_keys
from marl_uav.envs.spaces import EnvSpaces, masked_observation_spaces
from marl_uav.logits.table import LogitTable
from marl_uav.sim import core
from marl_uav.sim.observe import ObsLayout, global_state, observation, uav_observation
from marl_uav.sim.offload import top_u
from marl_uav.sim.rng import check_seed, stream
from marl_uav.sim.state import BatchState
from marl_uav.sim.world import World

if TYPE_CHECKING:
    from typing_extensions import Unpack

INFO_KEYS = (
    "slot",
    "uav_xy",
    "deviation_sq",
    "rate_bps",
    "offloaded",
    "upload_ok",
    "correct",
    "reward_inference",
    "reward_deviation",
    "slots_since_last_turn",
    "is_due",
    "return_since_last_turn",
)
"""Keys of every agent's info dict, at every step (see the env card for their meaning)."""

RENDER_MODES = ("human", "rgb_array")
"""The render modes of every view (AEC, parallel, joint)."""


def check_max_cycles(max_cycles: Any, num_slots: int) -> int:
    """The slot a view's episode ends at: `max_cycles` slots (every agent truncated there, the
    world's cycle being one slot) when it is given and shorter than the mission, else N (every
    agent terminated)."""
    if max_cycles is None:
        return num_slots
    if isinstance(max_cycles, (bool, np.bool_)) or not isinstance(max_cycles, (int, np.integer)) or max_cycles < 1:
        raise ValueError(f"max_cycles: expected a positive integer (slots) or None, got {max_cycles!r}")
    return min(int(max_cycles), num_slots)


def check_flag(name: str, value: Any) -> bool:
    """A constructor switch: a bool (or numpy bool), else ValueError (`bool("false")` is True)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}: expected True or False, got {value!r}")
    return bool(value)


def check_options(options: Any, where: str = "reset") -> None:
    """`reset(options=…)`: None or a dict, else ValueError. The envs read no option — the
    scenario is fixed at construction (`overrides=[...]`) and the episode by `seed=` — and a
    dict's contents are not read: PettingZoo's own compliance test (`api_test`) resets with
    `options={"options": 1}` and requires it to be accepted (the documented rule, docs/env.md)."""
    if options is None or isinstance(options, dict):
        return
    raise ValueError(f"{where}: options: expected None or a dict (its contents are not read), got {options!r}")


def _warn_short_key(note: str) -> None:
    warnings.warn(note, UserWarning, stacklevel=4)


def resolve_scenario(
    scenario: ScenarioConfig | None,
    config_path: str | None,
    overrides: list[str] | None,
    observe_entropy: bool | None = None,
) -> ScenarioConfig:
    """A ScenarioConfig, or one loaded from `config_path` (None = the paper defaults) + overrides;
    `observe_entropy` (if given) replaces `observation.observe_entropy` (False = HDRL-UE)."""
    if scenario is not None:
        if config_path is not None or overrides:
            raise ValueError("pass either scenario or config_path/overrides, not both")
        if not isinstance(scenario, ScenarioConfig):
            raise ValueError(f"scenario: expected a ScenarioConfig, got {type(scenario).__name__}")
        cfg = scenario
    else:
        cfg = load_scenario(config_path, scenario_keys(list(overrides or []), note=_warn_short_key))
    if observe_entropy is not None:
        check_flag("observe_entropy", observe_entropy)
    if observe_entropy is not None and bool(observe_entropy) != cfg.observation.observe_entropy:
        cfg = dataclasses.replace(
            cfg, observation=dataclasses.replace(cfg.observation, observe_entropy=bool(observe_entropy))
        )
    return cfg


class EnvSource(TypedDict, total=False):
    """Where a view's episodes come from: the keywords every view takes beside `scenario` (the
    AEC, parallel and joint views, the TorchRL env, `SingleAgentEnv`), declared once; a view
    takes them as `**source: Unpack[EnvSource]` and opens its episode with `open_episode`."""

    config_path: str | None
    """A scenario YAML file (values only) instead of `scenario`; none = the paper's defaults."""
    overrides: list[str] | None
    """`--set` overrides of that file (`["offload.max_offload=1", ...]`)."""
    split: str | None
    """The logit-table split episodes draw from (default `data.split`)."""
    table: LogitTable | None
    """A `LogitTable` to use instead of resolving `data.table`."""


SOURCE_KEYS = EnvSource.__optional_keys__
"""The keywords of `EnvSource`."""


def check_source(view: str, source: dict[str, Any] | EnvSource) -> None:
    """A keyword that is not a source's is a TypeError naming it and the view, as Python says of
    a keyword a function does not take."""
    unknown = sorted(set(source) - SOURCE_KEYS)
    if unknown:
        raise TypeError(f"{view}() got an unexpected keyword argument {unknown[0]!r}")


def open_episode(
    view: str, scenario: ScenarioConfig | None, source: EnvSource, observe_entropy: bool | None = None
) -> Episode:
    """The `Episode` of a view built from `scenario` or `source` (`resolve_scenario`; the keys
    checked first, `check_source`)."""
    check_source(view, source)
    cfg = resolve_scenario(scenario, source.get("config_path"), source.get("overrides"), observe_entropy)
    return Episode(cfg, table=source.get("table"), split=source.get("split"))


def next_episode_seed(
    seed: int | None, seed_rng: np.random.Generator | None, where: str = "reset"
) -> tuple[int, np.random.Generator]:
    """The views' episode-seed rule: (episode seed, the stream later unseeded resets draw from).
    A seed plays that episode and restarts the stream `stream(seed, "episode_seeds")`; None draws
    the next seed from the stream of the last seeded reset (OS entropy before any)."""
    if seed is not None:
        episode_seed = check_seed(seed, where, none_ok=True)
        return episode_seed, stream(episode_seed, "episode_seeds")
    if seed_rng is None:
        seed_rng = np.random.default_rng()
    return int(seed_rng.integers(0, 2**63 - 1)), seed_rng


class Episode:
    """A single-episode view of the simulator, shared by the env adapters."""

    def __init__(self, scenario: ScenarioConfig, *, table: LogitTable | None = None, split: str | None = None) -> None:
        self.world = World.build(scenario, table=table, split=split)
        self.layout = ObsLayout.of(self.world)
        self.scenario = scenario
        self.num_gds = scenario.num_gds
        self.num_slots = scenario.flight.num_slots
        self.max_offload = scenario.offload.max_offload
        self.decision_slots = tuple(bool(x) for x in self.world.schedule.is_decision_N)
        self.st: BatchState | None = None
        self.result: core.SlotResult | None = None
        self.seed: int | None = None
        self._seed_rng: np.random.Generator | None = None
        self._obs: np.ndarray | None = None
        self._uav: np.ndarray | None = None
        self.info: dict[str, Any] = {}

    # -- episode control --------------------------------------------------------------------
    def reset(self, seed: int | None) -> int:
        """Start an episode. seed=None continues the seed sequence of the last seeded reset (or
        OS entropy before any); the episode seed drives the sim's data stream. Returns it."""
        episode_seed, self._seed_rng = next_episode_seed(seed, self._seed_rng)
        self.st = core.reset(self.world, [episode_seed])
        self.seed = int(episode_seed)
        self.result = None
        self._obs = self._uav = None
        k = self.num_gds
        zeros_b = np.zeros(k, dtype=bool)
        self.info = {
            "slot": -1,
            "uav_xy": self.st.q_B2[0].copy(),
            "deviation_sq": 0.0,
            "rate_bps": np.zeros(k),
            "offloaded": zeros_b,
            "upload_ok": zeros_b,
            "correct": zeros_b,
            "reward_inference": 0.0,
            "reward_deviation": 0.0,
        }
        return self.seed

    @property
    def state_(self) -> BatchState:
        if self.st is None:
            raise RuntimeError("reset the env before stepping or observing it")
        return self.st

    @property
    def slot(self) -> int:
        return self.state_.slot

    @property
    def done(self) -> bool:
        return self.state_.slot >= self.num_slots

    def is_decision(self) -> bool:
        n = self.state_.slot
        return n < self.num_slots and self.decision_slots[n]

    # -- transitions (the sim's) ------------------------------------------------------------
    def select(self, scores_K: np.ndarray) -> np.ndarray:
        """(K,) bool: the top-U GDs by score, ties to the lower index (sim `top_u`)."""
        return top_u(scores_K[None, :], self.max_offload)[0]

    def decide(self, selected_K: np.ndarray, ratio_idx_K: np.ndarray) -> None:
        core.decide(self.world, self.state_, selected_K[None, :], ratio_idx_K[None, :])
        self._uav = None

    def advance(self, theta: float) -> core.SlotResult:
        st = self.state_
        n = st.slot
        res = core.advance(self.world, st, np.array([theta]))
        self.result = res
        self._obs = self._uav = None
        self.info = {
            "slot": n,
            "uav_xy": st.traj_BN2[0, n].copy(),
            "deviation_sq": float(res.deviation_sq_B[0]),
            "rate_bps": res.rate_BK[0],
            "offloaded": res.offloaded_BK[0],
            "upload_ok": res.upload_ok_BK[0],
            "correct": res.correct_BK[0],
            "reward_inference": float(res.reward_inference_B[0]),
            "reward_deviation": float(res.reward_deviation_B[0]),
        }
        return res

    # -- views --------------------------------------------------------------------------------
    def obs(self) -> np.ndarray:
        """o[n] (obs_dim,) float32, computed once per slot; do not mutate (adapters copy)."""
        if self._obs is None:
            self._obs = observation(self.world, self.state_)[0]
        return self._obs

    def uav_obs(self) -> np.ndarray:
        """o[n] ⊕ ξ ⊕ ω (uav_dim,) float32, once per slot (and again after a decision)."""
        if self._uav is None:
            self._uav = uav_observation(self.world, self.state_, self.obs()[None, :])[0]
        return self._uav

    def state(self) -> np.ndarray:
        return global_state(self.world, self.state_)[0]


OPTION_DEFAULTS: dict[str, bool] = {
    "box_actions": False,
    "reward_at_turn": True,
    "action_mask": False,
    "due_only": False,
    "every_slot": False,
}
"""The views' switches and their defaults (the env card, docs/env.md); a view refuses a
non-default value of a switch it does not have."""


class EpisodeViews:
    """The one constructor of every view (AEC, parallel, joint) — its arguments are the env
    card's — plus the introspection and rendering they share. A view names the switches it takes
    (`OPTIONS`) and builds its spaces in `_build()`."""

    VIEW: str = "env"
    OPTIONS: frozenset[str] = frozenset()
    metadata: dict[str, Any]

    def __init__(
        self,
        scenario: ScenarioConfig | None = None,
        *,
        box_actions: bool = False,
        render_mode: str | None = None,
        observe_entropy: bool | None = None,
        reward_at_turn: bool = True,
        action_mask: bool = False,
        due_only: bool = False,
        max_cycles: int | None = None,
        every_slot: bool | None = None,
        **source: Unpack[EnvSource],
    ) -> None:
        check_source(type(self).__name__, source)
        given = {**locals(), **source}
        self._kwargs = {
            k: v
            for k, v in given.items()
            if k not in ("self", "__class__", "source")
            and v is not None
            and not (k in OPTION_DEFAULTS and v == OPTION_DEFAULTS[k])
        }
        """The constructor's arguments (the joint view's `spec` records them, as `gymnasium.make` does)."""
        switches = {"box_actions": box_actions, "reward_at_turn": reward_at_turn, "action_mask": action_mask}
        switches["due_only"] = due_only
        if every_slot is None:  # PettingZoo's cycle (every agent one turn) where the view has the switch
            every_slot = max_cycles is not None and "every_slot" in self.OPTIONS
        switches["every_slot"] = every_slot
        for name, value in switches.items():
            check_flag(name, value)
            if name not in self.OPTIONS and bool(value) != OPTION_DEFAULTS[name]:
                takes = ", ".join(sorted(self.OPTIONS)) or "none of the switches"
                raise ValueError(f"{name}={value!r}: the {self.VIEW} view has no such switch (it takes {takes})")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode: expected one of {list(RENDER_MODES)} or None, got {render_mode!r}")
        self._ep = open_episode(type(self).__name__, scenario, source, observe_entropy)
        self.end_slot = check_max_cycles(max_cycles, self._ep.num_slots)
        """The slot the episode ends at (N, or `max_cycles` slots: then truncated)."""
        self.max_cycles = max_cycles
        self.box_actions = bool(box_actions)
        self.reward_at_turn = bool(reward_at_turn)
        self.action_mask = bool(action_mask)
        self.due_only = bool(due_only)
        self.every_slot = bool(every_slot)
        self.render_mode = render_mode
        self._renderer: Any = None
        self._build()

    def _build(self) -> None:
        """The view's spaces and state (after the episode and the switches are set)."""
        raise NotImplementedError

    def _agent_spaces(self, *, due_flag: bool) -> Any:
        """The multi-agent views' spaces (`possible_agents`, `action_spaces`, `observation_spaces`
        — Dicts with `action_mask=True` —, `state_space`); returns the `EnvSpaces`."""
        if self.action_mask and self.box_actions:
            raise ValueError("action_mask=True: masks the experts' Discrete ratio index; box_actions=True has none")
        sp = EnvSpaces.build(self._ep.world, self._ep.layout, box_actions=self.box_actions, due_flag=due_flag)
        self.possible_agents = list(sp.agents)
        self.action_spaces = sp.action
        self.observation_spaces = (
            masked_observation_spaces(sp.observation, sp.action) if self.action_mask else sp.observation
        )
        self.state_space = sp.state
        return sp

    def _ended(self) -> tuple[bool, bool]:
        """(terminated, truncated) after the slot just played: terminated at the mission's end,
        truncated at `max_cycles` slots before it."""
        n = self._ep.slot
        return n >= self._ep.num_slots, self.end_slot <= n < self._ep.num_slots

    @property
    def scenario(self) -> ScenarioConfig:
        """The resolved scenario config."""
        return self._ep.scenario

    @property
    def world(self) -> World:
        """The sim's static `World`."""
        return self._ep.world

    @property
    def sim_state(self) -> BatchState:
        """The sim's `BatchState` (B = 1) for heuristic agents: read it, do not change it."""
        return self._ep.state_

    @property
    def gd_xy(self) -> np.ndarray:
        """(K, 2) GD positions (m)."""
        return self._ep.world.gd_xy_K2.copy()

    @property
    def reference_xy(self) -> np.ndarray:
        """(N, 2) reference checkpoints q_ref[1..N] (m)."""
        return self._ep.world.ref_xy_N2.copy()

    @property
    def episode_seed(self) -> int | None:
        """The seed of the current episode (drives its data stream)."""
        return self._ep.seed

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """Render in `render_mode`; a positional `mode` (the pre-Gymnasium-0.26 call that some
        wrappers, e.g. RLlib's, still make) renders this frame in that mode instead."""
        if mode is not None and mode not in self.metadata["render_modes"]:
            raise ValueError(f"render: expected a mode in {self.metadata['render_modes']} or None, got {mode!r}")
        mode = mode if mode is not None else self.render_mode
        if mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        from marl_uav.envs.render import EpisodeRenderer

        if self._renderer is None:
            self._renderer = EpisodeRenderer(self._ep, fps=int(self.metadata.get("render_fps", 4)))
        if mode == "rgb_array":
            return self._renderer.rgb_array()
        self._renderer.show()
        return None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
