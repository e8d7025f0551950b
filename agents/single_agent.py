"""One agent learns, the rest act by given parts: a Gymnasium env for training one part of the
team with any single-agent library (SB3, CleanRL, …) — the ablation "swap one part, learn it".

`SingleAgentEnv(agent, others, scenario=None, **source)` (`source`: the keywords every view
takes, `marl_uav.envs.episode.EnvSource`: `config_path`, `overrides`, `split`, `table`);
`marl_uav.single_agent_env(agent=…, others=…)` also takes a run directory as `others` (its
deterministic team, `load_policy`). `others` is a `ComposedTeam`; its part for the
learning agent is not used. Default `others`: GI's parts (reference-path heading, greedy-entropy
router, max-feasible-ratio experts).

- `router`: one step per sync period (its decision slot to the next); observation o[n] at the
  decision slot; action Box(−1, 1, (K,)) priority scores (ranking only), the top U offload;
  reward the team reward summed over the period's slots.
- `experts`: one step per sync period; observation o[n] ⊕ ξ (the others' router's selection,
  K entries 0/1); action MultiDiscrete([|Ω|]·K) ratio indices, used for the selected GDs; reward
  the team reward summed over the period's slots.
- `uav`: one step per slot; observation the UAV observation o[n] ⊕ ξ ⊕ ω; action
  Box(−1, 1, (1,)), heading θ = π·a (the box view's rule); reward the team reward r[n].

Every Box action is Box(−1, 1), so SB3's `check_env` does not ask for a normalised action space.
Registered with Gymnasium (`import marl_uav`): `gymnasium.make("marl_uav/Router-v0")`,
`"marl_uav/Experts-v0"`, `"marl_uav/UAV-v0"` (keyword arguments as below). The same views over B
episodes in lockstep, as one native SB3 `VecEnv` over the batched sim:
`agents.single_agent_vec.SingleAgentVecEnv` (`marl_uav.single_agent_vec_env`); both run the
functions of this module (`act`, `fly_until_decision`, `prepare_turn`).

As in the AEC env, at a decision slot the router and experts decide before the UAV moves. The
slots before the first decision (slot 0 in the shipped scenarios, which decide at slot 1) carry no
router/expert action; their reward is reported in the reset info (`reward_before_first_decision`)
rather than dropped. Actions are checked, never clipped: an action outside its space is a
`ValueError` naming the agent, the space and what arrived, and the env does not change.
The episode seed rule is the AEC env's (`reset(seed=s)` plays episode s; `reset()` continues its
stream), so a policy trained here is evaluated on the same fixed test episodes as every other
team: wrap it as a part (`agents.base.RouterPart` & co.) in a `ComposedTeam` and call
`marl_uav.evaluation.metrics.evaluate_team` (examples/sb3_router.py does both).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agents.base import ComposedTeam
from agents.heuristics import GreedyEntropyRouter, MaxFeasibleRatio, ReferenceFollower
from marl_uav.config import ScenarioConfig
from marl_uav.envs.episode import EnvSource, check_options, check_source, open_episode
from marl_uav.envs.spaces import check_action_array
from marl_uav.sim import SlotResult, World
from marl_uav.sim.observe import ObsLayout
from marl_uav.sim.offload import top_u
from marl_uav.sim.rng import check_seed
from marl_uav.sim.state import BatchState

if TYPE_CHECKING:
    from typing_extensions import Unpack

AGENTS = ("router", "experts", "uav")

Decide = Callable[[np.ndarray, np.ndarray], None]
"""`decide(selected_BK, ratio_idx_BK)`: commit the period's decision (the sim's, or an `Episode`'s)."""
Advance = Callable[[np.ndarray], SlotResult]
"""`advance(theta_B)`: play one slot with these headings (the sim's, or an `Episode`'s)."""


def gi_parts() -> ComposedTeam:
    """GI's team: reference-path heading, greedy-entropy router, max-feasible-ratio experts."""
    return ComposedTeam(heading_part=ReferenceFollower(), router=GreedyEntropyRouter(), experts=MaxFeasibleRatio())


def check_one_part(agent: str, others: ComposedTeam | None) -> ComposedTeam:
    """The others' team for a one-part view of `agent` (GI's parts when None), or a ValueError."""
    if agent not in AGENTS:
        raise ValueError(f"agent: expected one of {list(AGENTS)}, got {agent!r}")
    if others is None:
        return gi_parts()
    if not isinstance(others, ComposedTeam):
        raise ValueError(
            f"others: expected a ComposedTeam (or, through marl_uav.single_agent_env, a run directory), "
            f"got {type(others).__name__}"
        )
    return others


def one_part_spaces(agent: str, layout: ObsLayout, num_gds: int, num_ratios: int) -> tuple[spaces.Box, spaces.Space]:
    """(observation space, action space) of one episode of the one-part view of `agent`."""
    f32, k = np.float32, num_gds
    if agent == "router":
        return spaces.Box(layout.obs_low, layout.obs_high, dtype=f32), spaces.Box(-1.0, 1.0, (k,), dtype=f32)
    if agent == "experts":
        lo = np.concatenate([layout.obs_low, np.zeros(k, f32)])
        hi = np.concatenate([layout.obs_high, np.ones(k, f32)])
        return spaces.Box(lo, hi, dtype=f32), spaces.MultiDiscrete(np.full(k, num_ratios))
    return spaces.Box(layout.uav_low, layout.uav_high, dtype=f32), spaces.Box(-1.0, 1.0, (1,), dtype=f32)


def check_one_part_action(agent: str, action: Any, space: spaces.Space, batch: int | None = None) -> np.ndarray:
    """The one-part views' action check (`check_action_array`, the views' one rule), before any
    state changes: one action of `space`, or `batch` rows of them (the VecEnv); returned shaped
    as the space's action ((batch,) + its shape), int64 ratio indices or float64 scores /
    headings, else a one-line ValueError naming `agent`."""
    shape = tuple(space.shape or ())
    want = shape if batch is None else (batch, *shape)
    where = f"an action in {space}" if batch is None else f"{batch} rows of an action in {space} (one per env)"
    if isinstance(space, spaces.MultiDiscrete):
        top = int(np.max(space.nvec)) - 1
        a = check_action_array(agent, action, where, shapes=(want,), low=0, high=top, integer=True)
    else:
        assert isinstance(space, spaces.Box)
        low, high = float(np.min(space.low)), float(np.max(space.high))
        a = check_action_array(agent, action, where, shapes=(want,), low=low, high=high)
    return a.reshape(want)


def fly_until_decision(others: ComposedTeam, world: World, st: BatchState, advance: Advance) -> np.ndarray:
    """Advance with the others' heading until a decision slot or the episodes' end (B episodes
    in lockstep); (B,) the team reward summed over the slots flown."""
    total = np.zeros(st.batch)
    while True:
        total = total + advance(others.heading_part.heading(world, st, explore=False)).reward_B
        if st.slot >= world.num_slots or world.schedule.is_decision(st.slot):
            return total


def prepare_turn(agent: str, others: ComposedTeam, world: World, st: BatchState, decide: Decide) -> np.ndarray | None:
    """Before the learning agent's turn: the experts learn on the others' router's selection
    (returned, (B, K)); the uav's turn at a decision slot comes after the others decided."""
    if st.slot >= world.num_slots:
        return None
    if agent == "experts":
        return top_u(others.router.scores(world, st, explore=False), world.cfg.offload.max_offload)
    if agent == "uav" and world.schedule.is_decision(st.slot):
        decide(*others.decide(world, st, explore=False))
    return None


def act(
    agent: str,
    others: ComposedTeam,
    world: World,
    st: BatchState,
    action_B: np.ndarray,
    selected_BK: np.ndarray | None,
    decide: Decide,
    advance: Advance,
) -> np.ndarray:
    """The learning agent's checked actions (B, …) for B episodes in lockstep: the uav's slot, or
    the router's / experts' decision and the flight to the next decision slot; (B,) the reward."""
    if agent == "uav":
        return advance(math.pi * action_B.reshape(-1).astype(np.float64)).reward_B
    if agent == "router":
        sel = top_u(action_B.astype(np.float64), world.cfg.offload.max_offload)
        decide(sel, np.where(sel, others.experts.ratio_indices(world, st, sel, explore=False), 0))
    else:
        assert selected_BK is not None
        decide(selected_BK, np.where(selected_BK, action_B.astype(np.int64), 0))
    return fly_until_decision(others, world, st, advance)


class SingleAgentEnv(gym.Env[np.ndarray, np.ndarray]):
    """See the module docstring."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        agent: str = "router",
        others: ComposedTeam | None = None,
        scenario: ScenarioConfig | None = None,
        **source: Unpack[EnvSource],
    ) -> None:
        check_source(type(self).__name__, source)
        self.agent, self.others = agent, check_one_part(agent, others)
        self.ep = open_episode(type(self).__name__, scenario, source)
        self.observation_space, self.action_space = one_part_spaces(
            agent, self.ep.layout, self.ep.num_gds, len(self.ep.world.ratios_W)
        )
        self._selected: np.ndarray | None = None

    # -- the sim, through the episode (B = 1; it keeps its per-slot caches) ----------------------
    def _decide(self, selected_BK: np.ndarray, ratio_idx_BK: np.ndarray) -> None:
        self.ep.decide(selected_BK[0], ratio_idx_BK[0])

    def _advance(self, theta_B: np.ndarray) -> SlotResult:
        return self.ep.advance(float(theta_B[0]))

    def _fly_until_decision(self) -> float:
        """Advance with the others' heading until a decision slot or the episode's end; the reward summed."""
        return float(fly_until_decision(self.others, self.ep.world, self.ep.state_, self._advance)[0])

    def _observe(self) -> np.ndarray:
        ep = self.ep
        if self.agent == "router":
            return ep.obs().copy()
        if self.agent == "uav":
            return ep.uav_obs().copy()
        assert self._selected is not None
        return np.concatenate([ep.obs(), self._selected.astype(np.float32)])

    def _prepare_turn(self) -> None:
        sel = prepare_turn(self.agent, self.others, self.ep.world, self.ep.state_, self._decide)
        if sel is not None:
            self._selected = sel[0]

    # -- Gymnasium API --------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        check_options(options)
        if options:
            raise ValueError(f"reset: options are not used by this env; got {sorted(options)}")
        if seed is not None:  # the views' one seed rule, before gymnasium reseeds np_random
            check_seed(seed, "reset", none_ok=True)
        super().reset(seed=None if seed is None else int(seed))
        s = self.ep.reset(seed)
        self.others.reset(s)
        before = 0.0
        if self.agent != "uav" and not self.ep.is_decision():
            before = self._fly_until_decision()
        self._prepare_turn()
        return self._observe(), {"episode_seed": s, "reward_before_first_decision": before}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        ep = self.ep
        if ep.st is None or ep.done:
            raise ValueError("step: the episode is over or not started; call reset()")
        a = check_one_part_action(self.agent, action, self.action_space)
        sel = None if self._selected is None else self._selected[None, :]
        r_B = act(self.agent, self.others, ep.world, ep.state_, a[None], sel, self._decide, self._advance)
        reward = float(r_B[0])
        self._prepare_turn()
        return self._observe(), reward, bool(ep.done), False, {"slot": ep.slot}
