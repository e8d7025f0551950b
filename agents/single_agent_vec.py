"""The one-part views as one native Stable-Baselines3 `VecEnv` over the batched simulator.

# Env card

`SingleAgentVecEnv(agent="router", others=None, scenario=None, *, config_path=None,
overrides=None, split=None, table=None, num_envs=16)` (also `marl_uav.single_agent_vec_env(…)`,
which takes a run directory as `others`): `num_envs` = B episodes of
`agents.single_agent.SingleAgentEnv(agent, others, …)` in lockstep, stepped by one call of the
sim (`marl_uav.sim`: `reset`, `decide`, `advance`, the observations) per slot for all B — no
per-episode Python env, no `DummyVecEnv`, no SuperSuit. Needs `stable-baselines3` (the
`ecosystem` extra).

- **Spaces** (one episode's, as SB3 expects): those of `SingleAgentEnv` for the same agent —
  `router` Box(−1, 1, (K,)) scores, `experts` MultiDiscrete([|Ω|]·K), `uav` Box(−1, 1, (1,))
  with θ = π·a; observations float32 (B, D).
- **Steps and rewards**: `SingleAgentEnv`'s (the same functions, `agents.single_agent.act` & co.,
  over B episodes): the router and the experts one step per sync period, the uav one per slot;
  reward the team reward summed over the slots the step played, as float32 (B,).
- **Auto-reset** (SB3's rule): all B episodes have N slots and end in the same step; that step
  returns `dones` all True, each info with `terminal_observation` (the episode's last
  observation) and `TimeLimit.truncated` False, and the observations of B fresh episodes.
  Infos carry `slot` (the sim's slot after the step); `reset_infos[i]` the episode seed and
  `reward_before_first_decision` (the reward of the slots before the first decision, as in
  `SingleAgentEnv`'s reset info). Wrap in SB3's `VecMonitor` for episode returns in the logs.
- **Seeding, the SB3 way**: `seed(s)` (what `PPO(seed=s)` calls) makes the next `reset()` play
  episode s + i in env i, and each env's later (auto-)resets continue that episode's seed
  stream — the same episodes as a `DummyVecEnv` of B `SingleAgentEnv`s seeded with `seed(s)`,
  observation for observation and reward for reward (tested); `reset()` without a seed
  continues every env's stream. `others.reset` is called with the first env's episode seed.
- **Bad input**: actions of another shape, dtype or outside the action space are a `ValueError`
  naming the agent, the expected space and what arrived, and nothing changes; `reset` with
  options is refused (no option is read); the constructor's arguments are checked as
  `SingleAgentEnv`'s, and `num_envs` must be a positive integer.

`marl-uav bench --section sb3` measures SB3 PPO training the router through this env against
the SuperSuit path (docs/ecosystem.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from agents.base import ComposedTeam
from agents.single_agent import (
    act,
    check_one_part,
    check_one_part_action,
    fly_until_decision,
    one_part_spaces,
    prepare_turn,
)
from marl_uav.config import ScenarioConfig
from marl_uav.envs.episode import EnvSource, check_source, next_episode_seed, resolve_scenario
from marl_uav.sim import SlotResult, World, advance, decide, observation, reset, uav_observation
from marl_uav.sim.observe import ObsLayout
from marl_uav.sim.state import BatchState

if TYPE_CHECKING:
    from typing_extensions import Unpack


class SingleAgentVecEnv(VecEnv):
    """See the module docstring (the env card)."""

    def __init__(
        self,
        agent: str = "router",
        others: ComposedTeam | None = None,
        scenario: ScenarioConfig | None = None,
        *,
        num_envs: int = 16,
        **source: Unpack[EnvSource],
    ) -> None:
        check_source(type(self).__name__, source)
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs: expected a positive integer (episodes in lockstep), got {num_envs!r}")
        self.agent, self.others = agent, check_one_part(agent, others)
        cfg = resolve_scenario(scenario, source.get("config_path"), source.get("overrides"))
        self.world = World.build(cfg, table=source.get("table"), split=source.get("split"))
        obs_space, action_space = one_part_spaces(
            agent, ObsLayout.of(self.world), self.world.num_gds, len(self.world.ratios_W)
        )
        self.render_mode = None  # read by VecEnv.__init__ (get_attr): this env does not render
        super().__init__(int(num_envs), obs_space, action_space)
        self._st: BatchState | None = None
        self._seed_rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._selected: np.ndarray | None = None  # experts: the others' router's selection (B, K)
        self._actions: np.ndarray | None = None
        self.episode_seeds: list[int] = []
        """The seeds of the B episodes now running (episode i is `SingleAgentEnv.reset(seed=…)`'s)."""

    # -- the sim ----------------------------------------------------------------------------------
    @property
    def state(self) -> BatchState:
        """The sim's `BatchState` of the B episodes (read it, do not change it)."""
        if self._st is None:
            raise ValueError("step: call reset() before step()")
        return self._st

    def _decide(self, selected_BK: np.ndarray, ratio_idx_BK: np.ndarray) -> None:
        decide(self.world, self.state, selected_BK, ratio_idx_BK)

    def _advance(self, theta_B: np.ndarray) -> SlotResult:
        return advance(self.world, self.state, theta_B)

    def _observe(self) -> np.ndarray:
        world, st = self.world, self.state
        o_BD = observation(world, st)
        if self.agent == "router":
            return o_BD
        if self.agent == "uav":
            return uav_observation(world, st, o_BD)
        assert self._selected is not None
        return np.concatenate([o_BD, self._selected.astype(np.float32)], axis=1)

    def _start(self, seeds: Sequence[int | None]) -> np.ndarray:
        """B fresh episodes (env i seeded by seeds[i], or continuing its stream), to the learning
        agent's first turn; their observations."""
        picked = [
            next_episode_seed(s, rng, f"reset: env {i}") for i, (s, rng) in enumerate(zip(seeds, self._seed_rngs))
        ]
        self.episode_seeds = [e for e, _ in picked]
        self._seed_rngs = [rng for _, rng in picked]
        world = self.world
        self._st = reset(world, self.episode_seeds)
        self.others.reset(self.episode_seeds[0])
        before = np.zeros(self.num_envs)
        if self.agent != "uav" and not world.schedule.is_decision(0):
            before = fly_until_decision(self.others, world, self._st, self._advance)
        self._turn()
        self.reset_infos = [
            {"episode_seed": s, "reward_before_first_decision": float(r)} for s, r in zip(self.episode_seeds, before)
        ]
        return self._observe()

    def _turn(self) -> None:
        sel = prepare_turn(self.agent, self.others, self.world, self.state, self._decide)
        if sel is not None:
            self._selected = sel

    def _checked(self, actions: Any) -> np.ndarray:
        """The B actions as an array, or a ValueError naming what was wrong (nothing changes)."""
        return check_one_part_action(self.agent, actions, self.action_space, batch=self.num_envs)

    # -- SB3's VecEnv API -------------------------------------------------------------------------
    def reset(self) -> VecEnvObs:
        if any(self._options):
            raise ValueError(f"reset: options are not used by this env; got {self._options}")
        obs = self._start(self._seeds)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = self._checked(actions)

    def step_wait(self) -> VecEnvStepReturn:
        world, st, a = self.world, self.state, self._actions
        if a is None:
            raise ValueError("step_wait: call step_async(actions) first")
        self._actions = None
        reward_B = act(self.agent, self.others, world, st, a, self._selected, self._decide, self._advance)
        self._turn()
        obs = self._observe()
        done = st.slot >= world.num_slots
        infos: list[dict[str, Any]] = [{"slot": st.slot} for _ in range(self.num_envs)]
        if done:  # SB3's auto-reset: the last observation in the info, the next episode's returned
            for i, info in enumerate(infos):
                info["terminal_observation"] = obs[i]
                info["TimeLimit.truncated"] = False
            obs = self._start([None] * self.num_envs)
        return obs, reward_B.astype(np.float32), np.full(self.num_envs, done), infos

    def close(self) -> None:
        self._st = None

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The attribute of the one batched env, once per index asked."""
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """The batched env's method, called once per index asked (the B episodes are one env)."""
        method = getattr(self, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
