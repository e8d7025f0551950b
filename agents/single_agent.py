"""One agent learns, the rest act by given parts: a Gymnasium env for training one part of the
team with any single-agent library (SB3, CleanRL, …) — the ablation "swap one part, learn it".

`SingleAgentEnv(agent, others, scenario=None, *, config_path=None, overrides=None, split=None,
table=None)`; `marl_uav.single_agent_env(agent=…, others=…)` also takes a run directory as
`others` (its deterministic team, `load_policy`). `others` is a `ComposedTeam`; its part for the
learning agent is not used. Default `others`: GI's parts (reference-path heading, greedy-entropy
router, max-feasible-ratio experts).

- `router`: one step per sync period (its decision slot to the next); observation o[n] at the
  decision slot; action Box(0, 1, (K,)) scores, the top U offload; reward the team reward
  summed over the period's slots.
- `experts`: one step per sync period; observation o[n] ⊕ ξ (the others' router's selection,
  K entries 0/1); action MultiDiscrete([|Ω|]·K) ratio indices, used for the selected GDs; reward
  the team reward summed over the period's slots.
- `uav`: one step per slot; observation the UAV observation o[n] ⊕ ξ ⊕ ω; action
  Box(−π, π, (1,)) heading; reward the team reward r[n].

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

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agents.base import ComposedTeam
from agents.heuristics import GreedyEntropyRouter, MaxFeasibleRatio, ReferenceFollower
from marl_uav.config import ScenarioConfig
from marl_uav.envs.episode import Episode, check_options, resolve_scenario
from marl_uav.envs.spaces import check_action_array
from marl_uav.logits.table import LogitTable
from marl_uav.sim.offload import top_u
from marl_uav.sim.rng import check_seed

AGENTS = ("router", "experts", "uav")


def gi_parts() -> ComposedTeam:
    """GI's team: reference-path heading, greedy-entropy router, max-feasible-ratio experts."""
    return ComposedTeam(heading_part=ReferenceFollower(), router=GreedyEntropyRouter(), experts=MaxFeasibleRatio())


class SingleAgentEnv(gym.Env[np.ndarray, np.ndarray]):
    """See the module docstring."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        agent: str = "router",
        others: ComposedTeam | None = None,
        scenario: ScenarioConfig | None = None,
        *,
        config_path: str | None = None,
        overrides: list[str] | None = None,
        split: str | None = None,
        table: LogitTable | None = None,
    ) -> None:
        if agent not in AGENTS:
            raise ValueError(f"agent: expected one of {list(AGENTS)}, got {agent!r}")
        if others is None:
            others = gi_parts()
        if not isinstance(others, ComposedTeam):
            raise ValueError(
                f"others: expected a ComposedTeam (or, through marl_uav.single_agent_env, a run directory), "
                f"got {type(others).__name__}"
            )
        self.agent, self.others = agent, others
        self.ep = Episode(resolve_scenario(scenario, config_path, overrides), table=table, split=split)
        lay, k = self.ep.layout, self.ep.num_gds
        w = len(self.ep.world.ratios_W)
        f32 = np.float32
        if agent == "router":
            self.observation_space = spaces.Box(lay.obs_low, lay.obs_high, dtype=f32)
            self.action_space = spaces.Box(np.zeros(k, f32), np.ones(k, f32), dtype=f32)
        elif agent == "experts":
            lo = np.concatenate([lay.obs_low, np.zeros(k, f32)])
            hi = np.concatenate([lay.obs_high, np.ones(k, f32)])
            self.observation_space = spaces.Box(lo, hi, dtype=f32)
            self.action_space = spaces.MultiDiscrete(np.full(k, w))
        else:
            self.observation_space = spaces.Box(lay.uav_low, lay.uav_high, dtype=f32)
            self.action_space = spaces.Box(np.array([-np.pi], f32), np.array([np.pi], f32), dtype=f32)
        self._selected: np.ndarray | None = None

    # -- the others' decisions ----------------------------------------------------------------
    def _others_decide(self) -> None:
        """At a decision slot: the others decide ξ and ω (the learning agent's part excluded)."""
        ep, world = self.ep, self.ep.world
        st = ep.state_
        sel = top_u(self.others.router.scores(world, st, explore=False), ep.max_offload)
        idx = np.where(sel, self.others.experts.ratio_indices(world, st, sel, explore=False), 0)
        ep.decide(sel[0], idx[0])

    def _fly_until_decision(self) -> float:
        """Advance with the others' heading until a decision slot or the episode's end; the reward summed."""
        ep, total = self.ep, 0.0
        while True:
            theta = self.others.heading_part.heading(ep.world, ep.state_, explore=False)
            total += float(ep.advance(float(theta[0])).reward_B[0])
            if ep.done or ep.is_decision():
                return total

    def _observe(self) -> np.ndarray:
        ep = self.ep
        if self.agent == "router":
            return ep.obs().copy()
        if self.agent == "uav":
            return ep.uav_obs().copy()
        assert self._selected is not None
        return np.concatenate([ep.obs(), self._selected.astype(np.float32)])

    def _prepare_turn(self) -> None:
        """Before the learning agent's turn: the experts learn on the others' router's selection;
        the uav's turn at a decision slot comes after the others decided."""
        ep, world = self.ep, self.ep.world
        if ep.done:
            return
        if self.agent == "experts":
            self._selected = top_u(self.others.router.scores(world, ep.state_, explore=False), ep.max_offload)[0]
        elif self.agent == "uav" and ep.is_decision():
            self._others_decide()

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
        space, k = self.action_space, self.ep.num_gds
        where = f"an action in {space}"  # the views' one check (`check_action_array`), before any change
        if self.agent == "experts":
            w = len(self.ep.world.ratios_W)
            a = check_action_array(self.agent, action, where, shapes=((k,),), low=0, high=w - 1, integer=True)
        elif self.agent == "router":
            a = check_action_array(self.agent, action, where, shapes=((k,),), low=0.0, high=1.0)
        else:
            a = check_action_array(self.agent, action, where, shapes=((1,),), low=-np.pi, high=np.pi)
        if self.agent == "uav":
            reward = float(ep.advance(float(a.reshape(-1)[0])).reward_B[0])
        else:
            world, st = ep.world, ep.state_
            if self.agent == "router":
                sel = top_u(a.astype(np.float64)[None, :], ep.max_offload)
                idx = np.where(sel, self.others.experts.ratio_indices(world, st, sel, explore=False), 0)
                ep.decide(sel[0], idx[0])
            else:
                assert self._selected is not None
                ep.decide(self._selected, np.where(self._selected, a.astype(np.int64), 0))
            reward = self._fly_until_decision()
        self._prepare_turn()
        return self._observe(), reward, bool(ep.done), False, {"slot": ep.slot}
