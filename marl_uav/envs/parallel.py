"""The parallel view of CoInference: one `step` per slot, every agent acts every slot.

Same agents, actions, rewards, infos and termination as the AEC env (see its env card in
`marl_uav.envs.coinference`), with these differences:

* every live agent submits an action every slot; only the actions of agents *due* this slot are
  used (and checked): `uav` every slot; `router` and every `expert_k` at a decision slot — an
  expert's action is used only if the router selects its GD in the same step, otherwise it is
  ignored. Actions of agents that are not due are ignored (any value, even None, or absent);
* each observation carries one more entry, `is_due` ∈ {0, 1}, at index 0 for every agent (so it
  stays at index 0 after SuperSuit's padding): whether that agent's action will be used in the
  coming slot; every info carries it too (`is_due`);
* the router, the experts and the uav decide simultaneously, so at a decision slot the uav's
  observation still shows ξ = ω = 0 (the period's decision is not known yet); in the AEC env
  the uav acts after the router and experts and sees it;
* `step` returns the team reward r[n] to every agent for the slot just played; after the last
  slot every agent is terminated and `agents` becomes empty. `info["return_since_last_turn"]`
  is the return earned since the agent was last due (its last turn), this slot included.

`due_only=True`: the observation, reward and info dicts of `step` hold only the agents due in
the coming slot (PettingZoo allows absent agents; `reset` still returns every agent, as
PettingZoo's parallel API test requires, `terminations`/`truncations` list every live agent, and
the final step returns every agent). A returned agent's reward is its return
since its previous turn (`return_since_last_turn`), so nothing is lost: an agent's rewards over
an episode add up to the episode return, as in the AEC env. Trade-offs: the router and experts
are asked only when their action counts (RLlib then samples one router step per period, as in
the AEC env), but vector wrappers that need every agent every step (SuperSuit's
`pettingzoo_env_to_vec_env_v1`, TorchRL's `PettingZooWrapper`, which takes an absent agent for
a dead one) need the default `due_only=False`.

`box_actions=True` gives every agent a Box(−1, 1) action (heading θ = π·a; router scores; expert
value → ratio index by |Ω| equal bins) and every observation one common range, so SuperSuit's
`pad_observations_v0` → `pad_action_space_v0` → `agent_indicator_v0` →
`pettingzoo_env_to_vec_env_v1` → `concat_vec_envs_v1` chain works with no clip or normalise
wrapper. The constructor takes the AEC env's arguments (except `reward_at_turn`) and `due_only`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from marl_uav.config import ScenarioConfig
from marl_uav.envs.episode import (
    RENDER_MODES,
    Episode,
    EpisodeViews,
    check_flag,
    check_options,
    reject_max_cycles,
    resolve_scenario,
)
from marl_uav.envs.spaces import EnvSpaces, check_expert, check_heading, check_scores
from marl_uav.logits.table import LogitTable
from marl_uav.sim.schedule import ROUTER, UAV, expert_name


class CoInferenceParallelEnv(EpisodeViews, ParallelEnv[str, np.ndarray, Any]):
    """The parallel env; see the module docstring."""

    metadata = {
        "name": "coinference_parallel_v0",
        "render_modes": list(RENDER_MODES),
        "is_parallelizable": True,
        "render_fps": 4,
    }

    def __init__(
        self,
        scenario: ScenarioConfig | None = None,
        *,
        config_path: str | None = None,
        overrides: list[str] | None = None,
        split: str | None = None,
        table: LogitTable | None = None,
        box_actions: bool = False,
        render_mode: str | None = None,
        observe_entropy: bool | None = None,
        due_only: bool = False,
        max_cycles: int | None = None,
    ) -> None:
        reject_max_cycles(max_cycles)
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode: expected one of {list(RENDER_MODES)} or None, got {render_mode!r}")
        box_actions = check_flag("box_actions", box_actions)
        self.due_only = check_flag("due_only", due_only)
        cfg = resolve_scenario(scenario, config_path, overrides, observe_entropy)
        self._ep = Episode(cfg, table=table, split=split)
        self._spaces = EnvSpaces.build(self._ep.world, self._ep.layout, box_actions=box_actions, due_flag=True)
        self.box_actions = box_actions
        self.render_mode = render_mode
        self.possible_agents = list(self._spaces.agents)
        self.agents: list[str] = []
        self.observation_spaces = self._spaces.observation
        self.action_spaces = self._spaces.action
        self.state_space = self._spaces.state
        self._experts = [expert_name(k) for k in range(cfg.num_gds)]
        self._renderer: Any = None
        self._last_turn: dict[str, int] = {}
        self._pending: dict[str, float] = {}

    def observation_space(self, agent: str) -> spaces.Space[Any]:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space[Any]:
        return self.action_spaces[agent]

    def _due(self) -> list[str]:
        """The live agents whose action the coming slot uses (all of them at a decision slot)."""
        if not self.agents:
            return []
        return list(self.agents) if self._ep.is_decision() else [UAV]

    def _observations(self, who: list[str]) -> dict[str, np.ndarray]:
        ep = self._ep
        due = 1.0 if ep.is_decision() else 0.0
        o, u = ep.obs(), ep.uav_obs()
        out = {}
        for a in who:
            src = u if a == UAV else o
            v = np.empty(len(src) + 1, dtype=np.float32)
            v[0] = 1.0 if a == UAV else due
            v[1:] = src
            out[a] = v
        return out

    def _infos(self, who: list[str], due: list[str]) -> dict[str, dict[str, Any]]:
        base, n, last, pend = self._ep.info, self._ep.slot, self._last_turn, self._pending
        d = set(due)
        return {
            a: {**base, "slots_since_last_turn": n - last[a], "is_due": a in d, "return_since_last_turn": pend[a]}
            for a in who
        }

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        check_options(options)
        self._ep.reset(seed)
        if seed is not None:
            for i, a in enumerate(self.possible_agents):
                self.action_spaces[a].seed(int(seed) + i)
        self.agents = list(self.possible_agents)
        self._last_turn = dict.fromkeys(self.agents, 0)
        self._pending = dict.fromkeys(self.agents, 0.0)
        if self._renderer is not None:
            self._renderer.reset()
        due = self._due()  # reset returns every agent (PettingZoo's contract), due_only or not
        return self._observations(self.agents), self._infos(self.agents, due)

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict[str, Any]]]:
        ep = self._ep
        if not self.agents:
            what = "reset() was not called yet" if ep.st is None else "the episode is over (all agents terminated)"
            raise ValueError(f"step: {what}; call reset()")
        if not isinstance(actions, dict):
            raise ValueError(
                f"step: expected a dict of actions keyed by agent (e.g. {{'uav': ..., 'router': ...}}), got "
                f"{type(actions).__name__}: {actions!r:.120}"
            )
        extra = [a for a in actions if a not in self._spaces.observation]
        if extra:
            raise ValueError(f"step: actions for unknown agents {extra}; expected agents {self.agents}")
        n = ep.slot
        decision = ep.is_decision()
        # Check every due action before anything changes: a rejected step leaves the env as it was.
        if decision:
            scores = check_scores(ROUTER, self._action(actions, ROUTER, n), self.action_spaces[ROUTER], ep.num_gds)
            selected = ep.select(scores)
            idx = np.zeros(ep.num_gds, dtype=np.int64)
            for k in np.flatnonzero(selected):
                a = self._experts[k]
                idx[k] = check_expert(
                    a, self._action(actions, a, n), self.action_spaces[a], self._spaces.num_ratios, self.box_actions
                )
        theta = check_heading(UAV, self._action(actions, UAV, n), self.action_spaces[UAV], self.box_actions)
        pending = self._pending
        for a in self._due():  # their turn: what they earn from now on follows from this action
            pending[a] = 0.0
        if decision:
            self._last_turn[ROUTER] = n
            for k in np.flatnonzero(selected):
                self._last_turn[self._experts[k]] = n
            ep.decide(selected, idx)
        self._last_turn[UAV] = n
        res = ep.advance(theta)
        r = float(res.reward_B[0])
        agents = self.agents
        for a in agents:
            pending[a] += r
        due = [] if res.done else self._due()
        who = agents if (res.done or not self.due_only) else due
        obs = self._observations(who)
        infos = self._infos(who, due)
        rewards = {a: pending[a] for a in who} if self.due_only else dict.fromkeys(agents, r)
        terminations = dict.fromkeys(agents, bool(res.done))
        truncations = dict.fromkeys(agents, False)
        if res.done:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    @staticmethod
    def _action(actions: dict[str, Any], agent: str, slot: int) -> Any:
        if agent not in actions:
            raise ValueError(f"{agent}: due at slot {slot} but no action was given (got actions for {list(actions)})")
        return actions[agent]

    def state(self) -> np.ndarray:
        if self._ep.st is None:
            raise ValueError("state: call reset() before state()")
        return self._ep.state()
