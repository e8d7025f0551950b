"""The parallel view of CoInference: one `step` per slot, every agent acts every slot.

Same agents, actions, infos and termination as the AEC env (see its env card in
`marl_uav.envs.coinference`), with these differences:

* every live agent submits an action every slot; only the actions of agents *due* this slot are
  used (and checked): `uav` every slot; `router` and every `expert_k` at a decision slot — an
  expert's action is used only if the router selects its GD in the same step, otherwise it is
  ignored. Actions of agents that are not due are ignored (any value, even None, or absent);
* each observation carries one more entry, `is_due` ∈ {0, 1}, at index 0 for every agent (so it
  stays at index 0 after SuperSuit's padding): whether that agent's action will be used in the
  coming slot; every info carries it too (`is_due`); `action_mask=True` says it the standard way
  (a Dict observation with `observation` and, for the Discrete experts, `action_mask`: every
  index when due, only index 0 when the action will be ignored);
* the router, the experts and the uav decide simultaneously, so at a decision slot the uav's
  observation still shows ξ = ω = 0 (the period's decision is not known yet); in the AEC env
  the uav acts after the router and experts and sees it;
* rewards (`reward_at_turn=True`, the default): an agent gets a reward only in a step that used
  its action — the return it earned since its previous used action, this slot included (the uav:
  r[n] every slot; the router at each decision slot; an expert when its GD was selected) — and 0
  in every other step, so a learner does not credit ignored actions; at the last step every
  agent gets what it has left, so each agent's rewards add up to the episode return.
  `reward_at_turn=False`: the team reward r[n] to every agent every step.
  `info["return_since_last_turn"]` is the return earned since the agent's last used action.
* after the last slot (or `max_cycles` slots: truncated) every agent is done and `agents`
  becomes empty.

`due_only=True`: only the agents whose action counts are asked. A decision slot takes two steps:
the first asks the `router` alone (the world does not advance), the second the experts of the
selected GDs and the `uav` (which then sees ξ, with ω = 0); other slots ask the `uav`. Each step's
observation, reward and info dicts hold only the agents asked next (`reset` returns every agent,
as PettingZoo's parallel API test requires; `terminations`/`truncations` list every live agent;
the final step returns every agent), and a returned agent's reward is what it earned since it
was last returned, so each agent's rewards add up to the episode return. RLlib then samples one
router step per period and U expert steps (not K); vector wrappers that need every agent every
step (SuperSuit's `pettingzoo_env_to_vec_env_v1`, TorchRL's `PettingZooWrapper`, which takes an
absent agent for a dead one) need the default `due_only=False`.

`box_actions=True` gives every agent a Box(−1, 1) action (heading θ = π·a; router scores; expert
value → ratio index by |Ω| equal bins) and every observation one common range, so SuperSuit's
`pad_observations_v0` → `pad_action_space_v0` → `agent_indicator_v0` →
`pettingzoo_env_to_vec_env_v1` → `concat_vec_envs_v1` chain works with no clip or normalise
wrapper. The constructor is the AEC env's (`EpisodeViews`), switches `box_actions`,
`reward_at_turn`, `action_mask`, `due_only`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from marl_uav.envs.episode import RENDER_MODES, EpisodeViews, check_options
from marl_uav.envs.spaces import check_expert, check_heading, check_scores, with_action_mask
from marl_uav.sim.schedule import ROUTER, UAV, expert_name


class CoInferenceParallelEnv(EpisodeViews, ParallelEnv[str, Any, Any]):
    """The parallel env; see the module docstring."""

    metadata = {
        "name": "coinference_parallel_v0",
        "render_modes": list(RENDER_MODES),
        "is_parallelizable": True,
        "render_fps": 4,
    }
    VIEW = "parallel"
    OPTIONS = frozenset({"box_actions", "reward_at_turn", "action_mask", "due_only"})

    def _build(self) -> None:
        if self.due_only and not self.reward_at_turn:
            raise ValueError(
                "due_only=True: returns each agent's reward when it is next asked (reward_at_turn=True); "
                "reward_at_turn=False needs every agent every step"
            )
        ep = self._ep
        self._spaces = self._agent_spaces(due_flag=True)
        self.agents: list[str] = []
        self._experts = [expert_name(k) for k in range(ep.num_gds)]
        self._last_turn: dict[str, int] = {}
        self._since: dict[str, float] = {}  # return since the agent's last used action
        self._pending: dict[str, float] = {}  # return earned and not yet delivered
        self._selected: np.ndarray | None = None  # due_only: the router's choice, experts not yet asked

    def observation_space(self, agent: str) -> spaces.Space[Any]:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space[Any]:
        return self.action_spaces[agent]

    def _due(self) -> list[str]:
        """The live agents asked for the coming step (whose action it may use)."""
        if not self.agents:
            return []
        if not self._ep.is_decision():
            return [UAV]
        if not self.due_only:
            return list(self.agents)
        if self._selected is None:
            return [ROUTER]
        return [*(self._experts[k] for k in np.flatnonzero(self._selected)), UAV]

    def _observations(self, who: list[str], due: list[str]) -> dict[str, Any]:
        ep = self._ep
        d = set(due)
        o, u = ep.obs(), ep.uav_obs()
        out: dict[str, Any] = {}
        for a in who:
            src = u if a == UAV else o
            v = np.empty(len(src) + 1, dtype=np.float32)
            v[0] = 1.0 if a in d else 0.0
            v[1:] = src
            out[a] = with_action_mask(self.observation_spaces[a], v, a in d) if self.action_mask else v
        return out

    def _infos(self, who: list[str], due: list[str]) -> dict[str, dict[str, Any]]:
        base, n, last, since = self._ep.info, self._ep.slot, self._last_turn, self._since
        d = set(due)
        return {
            a: {**base, "slots_since_last_turn": n - last[a], "is_due": a in d, "return_since_last_turn": since[a]}
            for a in who
        }

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
        check_options(options)
        self._ep.reset(seed)
        if seed is not None:
            for i, a in enumerate(self.possible_agents):
                self.action_spaces[a].seed(int(seed) + i)
        self.agents = list(self.possible_agents)
        self._last_turn = dict.fromkeys(self.agents, 0)
        self._since = dict.fromkeys(self.agents, 0.0)
        self._pending = dict.fromkeys(self.agents, 0.0)
        self._selected = None
        if self._renderer is not None:
            self._renderer.reset()
        due = self._due()  # reset returns every agent (PettingZoo's contract), due_only or not
        return self._observations(self.agents, due), self._infos(self.agents, due)

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[dict[str, Any], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict[str, Any]]]:
        ep = self._ep
        if not self.agents:
            what = "reset() was not called yet" if ep.st is None else "the episode is over (all agents are done)"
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
        if self.due_only and decision and self._selected is None:
            return self._router_step(actions, n)
        # Check every used action before anything changes: a rejected step leaves the env as it was.
        if decision:
            if self._selected is not None:  # due_only: the router chose in the step before
                selected = self._selected
            else:
                sc = check_scores(ROUTER, self._action(actions, ROUTER, n), self.action_spaces[ROUTER], ep.num_gds)
                selected = ep.select(sc)
            idx = np.zeros(ep.num_gds, dtype=np.int64)
            for k in np.flatnonzero(selected):
                a = self._experts[k]
                idx[k] = check_expert(
                    a, self._action(actions, a, n), self.action_spaces[a], self._spaces.num_ratios, self.box_actions
                )
        theta = check_heading(UAV, self._action(actions, UAV, n), self.action_spaces[UAV], self.box_actions)
        used = [UAV]
        if decision:
            used += [ROUTER] if self._selected is None else []
            used += [self._experts[k] for k in np.flatnonzero(selected)]
            for a in used:
                self._last_turn[a] = n
            ep.decide(selected, idx)
            self._selected = None
        self._last_turn[UAV] = n
        since, pending = self._since, self._pending
        for a in used:  # their turn: what they earn from now on follows from this action
            since[a] = 0.0
        res = ep.advance(theta)
        r = float(res.reward_B[0])
        agents = self.agents
        for a in agents:
            since[a] += r
            pending[a] += r
        terminated, truncated = self._ended()
        end = terminated or truncated
        due = [] if end else self._due()
        who = agents if (end or not self.due_only) else due
        obs = self._observations(who, due)
        infos = self._infos(who, due)
        if not self.reward_at_turn:
            rewards = dict.fromkeys(agents, r)
        else:
            paid = agents if end else (due if self.due_only else used)
            rewards = {a: 0.0 for a in who}
            for a in paid:
                rewards[a], pending[a] = pending[a], 0.0
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        if end:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def _router_step(
        self, actions: dict[str, Any], n: int
    ) -> tuple[dict[str, Any], dict[str, float], dict[str, bool], dict[str, bool], dict[str, dict[str, Any]]]:
        """due_only, the first step of a decision slot: the router's; the world does not advance."""
        ep = self._ep
        scores = check_scores(ROUTER, self._action(actions, ROUTER, n), self.action_spaces[ROUTER], ep.num_gds)
        self._selected = ep.select(scores)
        self._last_turn[ROUTER] = n
        self._since[ROUTER] = 0.0
        due = self._due()
        rewards = {a: self._pending[a] for a in due}
        for a in due:
            self._pending[a] = 0.0
        obs = self._observations(due, due)
        uav_obs = obs[UAV][1:] if not self.action_mask else obs[UAV]["observation"][1:]
        k = ep.num_gds
        uav_obs[-2 * k : -k] = self._selected  # the uav sees ξ of this period (ω is decided with it)
        infos = self._infos(due, due)
        agents = self.agents
        return obs, rewards, dict.fromkeys(agents, False), dict.fromkeys(agents, False), infos

    @staticmethod
    def _action(actions: dict[str, Any], agent: str, slot: int) -> Any:
        if agent not in actions:
            raise ValueError(f"{agent}: due at slot {slot} but no action was given (got actions for {list(actions)})")
        return actions[agent]

    def state(self) -> np.ndarray:
        if self._ep.st is None:
            raise ValueError("state: call reset() before state()")
        return self._ep.state()
