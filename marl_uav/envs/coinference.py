"""# CoInference — UAV-assisted cooperative edge inference (AEC env card)

| | |
|---|---|
| id | `marl_uav/CoInference-v0` (`pettingzoo.make("aec", "marl_uav/CoInference-v0")` after `import marl_uav`) |
| import | `marl_uav.env()` (with PettingZoo's `OrderEnforcingWrapper`), `marl_uav.raw_env(...)` |
| agents | `uav`, `router`, `expert_0` … `expert_{K-1}` (fixed for the episode) |
| actions | `uav` Box([-π], [π]) heading (rad); `router` Box(0, 1, (K,)) priority scores; `expert_k` Discrete(\\|Ω\\|) |
| box view | `box_actions=True`: every action Box(−1, 1), observations on one range (see Arguments) |
| observations | flat float32 Box: `uav` o ⊕ ξ ⊕ ω; `router`, `expert_k` o |
| state | `state()` / `state_space`: uav observation ⊕ rates / r_max ⊕ delivered bits / D |
| parallel API | no (`metadata["is_parallelizable"] = False`); use `marl_uav.parallel_env()` |

The mission (paper §II–III): a UAV flies N slots from the start back to the end point while K
ground devices (GDs) run a split CNN. Every sync period (N_sync slots) each GD senses a sample;
after N_local slots of local inference the router picks at most U GDs to offload, each picked
GD's expert picks a compression ratio ω ∈ Ω, and the upload over the rest of the period succeeds
iff the channel along the flown positions carries ω·D bits. The physics is `marl_uav.sim`; this
module only turns it into PettingZoo's agent-by-agent protocol.

## Turn order
Inside slot n, at a decision slot (n = m + N_local): `router`, then the `expert_k` of each
selected GD in index order, then `uav`; at every other slot only `uav`. The world advances one
slot after `uav` acts. The sim's `Schedule.turn_order` answers who acts. The router's scores are
turned into the selection at once (top-U, ties to the lower index, sim `top_u`), so the right
experts are asked; the experts' ratio indices are committed to the sim (`decide`) when the last
selected expert has acted, so the uav's observation at a decision slot already shows this
period's ξ and ω; `advance` runs when `uav` acts.

`every_slot=True` (PettingZoo's cycle: every agent one turn per cycle; the default when
`max_cycles` is given, see Termination): every slot gives `router`, every `expert_k` (index
order) and `uav` a turn, in that order; a turn that is not due (the router outside decision
slots, an expert whose GD was not selected) is ignored — its action is not read, it earns
nothing, its info says `is_due` False (with `action_mask=True` only index 0 is allowed) — so the
episode under the same used actions is the native order's, reward for reward.

## Observations
o[n] = (n/N, q[n] normalised by the area, t_1..t_K / log C) — the paper's o[n]
(`observation.extra_features` appends per-GD rates / r_max and GD positions relative to the
UAV; `observation.outlook` then each GD's channel outlook for the period on the duty path:
capacity share and fitting ratio, `marl_uav.sim.observe.duty_outlook`). `uav` sees
o[n] ⊕ ξ (K) ⊕ ω (K) of the current period (zeros before its decision).
HDRL-UE: `raw_env(observe_entropy=False)` (or the config's `observation.observe_entropy=false`)
zeroes the entropies. Bounds come from `ObsLayout` (config only). `observe(agent)` is valid for
every agent at every step, also after the end (then n/N = 1); each call returns a fresh array.

## Rewards
The team reward r[n] = −Σ_k CE_k·[n ends a period] − λ‖q[n] − q_ref[n]‖² (km²) is earned when
the slot advances (in the `uav`'s step); `reward.inference = errors | expected_errors` charges
each answer its error (or its expected error given the local entropy) in place of CE_k. Two ways
to hand it out (`reward_at_turn`):

* `reward_at_turn=True` (the default): each agent gets, in its own step, the return it earned
  since its previous own step — the uav r[n] at once (its step advances the world), the router
  and the experts the return of the slots since they last acted — and at the final slot every
  agent gets what is left. So a library that reads the rewards dict of the acting agent's own
  step (TorchRL's `PettingZooWrapper`, Tianshou's `PettingZooEnv`, SB3 through the parallel view)
  sees every agent's return at its own steps, and `last()` (PettingZoo's bookkeeping, RLlib's
  `PettingZooEnv`) shows it too; every agent's rewards add up to the episode return. The return
  of a decision is only known N_sync slots later, so it arrives at the agent's next own step:
  with `last()` that is the turn after next (one decision late for a `last()`-based learner).
* `reward_at_turn=False`: r[n] goes to every agent in the uav's step, and `last()` gives each
  agent the sum since its own last turn — on time for `last()` (RLlib), but 0 in the router's
  and experts' own steps for a library that reads those.

Measured per library (one episode each, `examples/consumer_table.py`; docs/ecosystem.md). Every
agent's info also carries `return_since_last_turn` (the return earned since its own last turn not
yet delivered; with `reward_at_turn=False` what `last()` will give it).

## Termination
After slot N every agent is terminated (the mission cycle is over); every agent then steps
`None` once, in `possible_agents` order, as PettingZoo expects. `max_cycles=M` (M < N) ends the
episode after M slots with every agent truncated instead. A cycle is one slot; PettingZoo counts
a cycle as every agent's turn (its `max_cycles_test` checks that most agents had M + 1 turns), so
with `max_cycles` the AEC env takes `every_slot=True` unless told `every_slot=False` (then the
router and experts act at their own rates inside the M slots, as without `max_cycles`), and
`pettingzoo.test.max_cycles_test(marl_uav)` passes.

## Action masks
`action_mask=True` (not with `box_actions`): every observation is a Dict, PettingZoo's convention,
with the flat `observation` and, for the experts (Discrete ratio index), `action_mask` (int8, |Ω|):
all ones while the agent's action is used, only index 0 otherwise (a masked categorical policy
then has one choice and learns nothing from it). The uav's and router's actions are Boxes: no mask.

## Infos
Every agent's info has the same keys and shapes at every step (TorchRL needs it). They describe
the last slot the world advanced (they are refreshed when it advances):
`slot` (int, −1 after reset), `uav_xy` (2,) float (m, the position during that slot),
`deviation_sq` (m², ‖q[n] − q_ref[n]‖²), `rate_bps` (K,) float (the uplink rate at q[n]),
`offloaded`, `upload_ok`, `correct` (K,) bool (filled at a period's last slot, else False),
`reward_inference`, `reward_deviation` (the two reward terms; their sum is the reward),
`slots_since_last_turn` (int, slot advances since this agent last acted, or since reset), and,
updated at every step, `is_due` (bool: the agent acts before the world next advances, as far as
known now: the uav always, the router at a decision slot until it acts, an expert once the
router has selected its GD until it acts; all False after the end) and
`return_since_last_turn` (float, see Rewards; with `reward_at_turn` the return not yet delivered).
The lead trainer's `collect_aec` reads `reward_inference`, `deviation_sq`, `correct`,
`offloaded` and `upload_ok` from `infos["uav"]`.

## Arguments
One signature for the AEC, parallel and joint views (`marl_uav.envs.episode.EpisodeViews`;
a view refuses a switch it does not have, e.g. `due_only` outside the parallel view; the source
keywords `config_path` … `table` are `marl_uav.envs.episode.EnvSource`, every view's):
`raw_env(scenario=None, *, config_path=None, overrides=None, split=None, table=None,
box_actions=False, render_mode=None, observe_entropy=None, reward_at_turn=True,
action_mask=False, due_only=False, max_cycles=None, every_slot=None)`:
- `scenario`: a resolved `ScenarioConfig`; or `config_path` (YAML, values only) and/or
  `overrides` (`["offload.max_offload=1", ...]`, `--set` syntax); none = the paper's defaults.
  Bad values raise `ConfigError` naming the field.
- `split`: the logit-table split episodes draw from (default `data.split`).
- `table`: a `LogitTable` to use instead of resolving `data.table`.
- `box_actions`: the normalised box view: every action is Box(−1, 1): `uav` (1,) with heading
  θ = π·a; `router` (K,) priority scores (ranking only); `expert_k` (1,), value x → ratio index by
  |Ω| equal bins of [−1, 1] (`expert_bin`: ⌊(x+1)/2·|Ω|⌋, x = 1 → the last). Every observation
  entry (and the state) is declared on one common range [L, H] (L = min(0, all lows), H = max(1,
  all highs), `spaces.common_range`; the values are those of the default view). So SuperSuit's
  `pad_observations_v0 → pad_action_space_v0 → agent_indicator_v0 → pettingzoo_env_to_vec_env_v1
  → concat_vec_envs_v1` needs no clip or normalise wrapper, and SB3's checker does not warn.
- `reward_at_turn`, `action_mask`: see Rewards, Action masks; `due_only`: parallel view only.
- `max_cycles`: end (truncate) the episode after that many slots (see Termination); also from
  `pettingzoo.make(..., max_cycles=…)`.
- `every_slot`: AEC only; every agent a turn every slot (see Turn order); None (the default) =
  True when `max_cycles` is given, else False.
- `render_mode`: `"rgb_array"` (an (H, W, 3) uint8 frame) or `"human"` (a pygame window;
  headless, it warns once and draws nothing).
- `observe_entropy`: if given, replaces `observation.observe_entropy` (False = HDRL-UE: the
  entropies in o[n] are zeros); `env.unwrapped.scenario` shows the value in force.

`marl_uav.env(**kw)` = `raw_env(**kw)` inside PettingZoo's `OrderEnforcingWrapper` (a subclass
that forwards the per-turn reads in one hop; same checks). The Box spaces are `BoundedBox`, a
`gymnasium.spaces.Box` whose `sample()` draws the same values as Gymnasium's from the same
generator, ~6× faster.

Rendering: `render()` renders in `render_mode`; `render(mode)` (the positional call RLlib's
wrappers make) renders that frame in `mode`, on `raw_env` and on `marl_uav.env()` (whose wrapper
keeps PettingZoo's reset-first check).

`reset(seed=s)` rebuilds the episode from the sim's `reset(world, [s])` (the seed drives the
data stream; the GD placement is the scenario seed's) and seeds every action space (s + i for the
i-th agent); `reset()` continues the seed sequence of the last seeded reset.

Introspection: `env.unwrapped.scenario` (resolved config), `.gd_xy` (K, 2) and `.reference_xy`
(N, 2) in metres, `.world` (the sim's `World`), `.sim_state` (its `BatchState`, B = 1; read it,
do not change it), `.episode_seed`.

## Bad input
A wrong action raises `ValueError` naming the agent, the expected space and what arrived: a
NaN, infinite or out-of-[−π, π] heading (no silent clipping: wrap the env in `ClipHeading` to
clip/wrap on purpose), a heading, score or box value that is not a real number (bool, complex,
string), a wrong shape, an expert index out of range or not an integer, NaN router scores. A
rejected action changes nothing: `rewards`, the cumulative rewards, `infos`, the turn and the
sim state stay bit-identical, so catching the error and stepping a corrected action is safe
(the same holds for the parallel and joint views). `reset(seed=…)` takes None or a
non-negative integer (Python or numpy, not bool), in every view and in the sim;
`reset(options=…)` takes None or a dict whose contents are not read (no view has options: the
scenario is fixed at construction; PettingZoo's `api_test` resets with `{"options": 1}`), anything
else is a `ValueError`. `step`, `last`, `observe` and `state` before the first `reset`, and `step`
once every agent is removed, raise a `ValueError` saying to call `reset()`; the switches
(`box_actions`, `reward_at_turn`, `observe_entropy`, the parallel env's `due_only`) must be bools
(`"false"` is refused, not read as True) and `table` a `LogitTable`.
`env.unwrapped.act(agent, action)` steps with an explicit agent and raises if it is not that
agent's turn.

## Version history
- v0 (marl_uav 0.1.0): first release. Later in 0.1.0 (unreleased): the box view normalised to
  Box(−1, 1) actions and one observation range (was θ in [−π, π], scores and experts in [0, 1]);
  `is_due` and `return_since_last_turn` infos; `reward_at_turn` (the default since: rewards at
  each agent's own step); `action_mask`; `max_cycles` as truncation; the parallel view's
  rewards only for used actions and `due_only`'s two-step decision slots; `render(mode)`;
  `import marl_uav` registers the ids; `every_slot` (the default with `max_cycles`).
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from gymnasium import spaces
from pettingzoo import AECEnv
from pettingzoo.utils import BaseWrapper
from pettingzoo.utils.env_logger import EnvLogger
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from marl_uav.envs.episode import RENDER_MODES, EpisodeViews, check_options
from marl_uav.envs.joint import CoInferenceJointEnv
from marl_uav.envs.parallel import CoInferenceParallelEnv
from marl_uav.envs.spaces import check_expert, check_heading, check_scores, with_action_mask
from marl_uav.sim.schedule import ROUTER, UAV


class CoInferenceEnv(EpisodeViews, AECEnv[str, np.ndarray, Any]):
    """The AEC env; see the module docstring (the env card)."""

    metadata = {
        "name": "coinference_v0",
        "render_modes": list(RENDER_MODES),
        "is_parallelizable": False,
        "render_fps": 4,
    }

    VIEW = "AEC"
    OPTIONS = frozenset({"box_actions", "reward_at_turn", "action_mask", "every_slot"})

    def _build(self) -> None:
        self._spaces = self._agent_spaces(due_flag=False)
        self.agents: list[str] = []
        self._expert_k = {a: k for k, a in enumerate(self.possible_agents[2:])}
        self._every_slot_queue = [ROUTER, *self.possible_agents[2:], UAV]
        self._finished = True  # until reset: `step` then says to call reset()

    def _slot_queue(self, decision: bool) -> list[str]:
        """Who takes a turn in a slot, in order: every agent with `every_slot` (router, experts,
        uav); else the router at a decision slot (its selected experts are queued when it has
        acted), then the uav."""
        if self.every_slot:
            return self._every_slot_queue
        return [ROUTER] if decision else [UAV]

    # -- spaces -------------------------------------------------------------------------------
    def observation_space(self, agent: str) -> spaces.Space[Any]:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space[Any]:
        return self.action_spaces[agent]

    # -- API ----------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> None:
        check_options(options)
        ep = self._ep
        ep.reset(seed)
        if seed is not None:
            for i, a in enumerate(self.possible_agents):
                self.action_spaces[a].seed(int(seed) + i)
        agents = list(self.possible_agents)
        self.agents = agents
        self.rewards = dict.fromkeys(agents, 0.0)
        self._cumulative_rewards = dict.fromkeys(agents, 0.0)
        self.terminations = dict.fromkeys(agents, False)
        self.truncations = dict.fromkeys(agents, False)
        self._last_turn = dict.fromkeys(agents, 0)
        self._pending = dict.fromkeys(agents, 0.0)  # return earned since each agent's own last turn
        self._rewarded = False
        self._finished = False
        self._selected = np.zeros(ep.num_gds, dtype=bool)
        self._ratio_idx = np.zeros(ep.num_gds, dtype=np.int64)
        self._queue: list[str] = self._slot_queue(ep.is_decision())
        self._qi = 0
        self.agent_selection = self._queue[0]
        due = self._due_now()
        self.infos = {
            a: {**ep.info, "slots_since_last_turn": 0, "is_due": a in due, "return_since_last_turn": 0.0}
            for a in agents
        }
        if self._renderer is not None:
            self._renderer.reset()

    def observe(self, agent: str) -> Any:
        if self._ep.st is None:
            raise ValueError("observe: call reset() before observe()")
        if agent == UAV:
            obs = self._ep.uav_obs().copy()
        elif agent not in self.observation_spaces:
            raise ValueError(f"observe: unknown agent {agent!r}; expected one of {self.possible_agents}")
        else:
            obs = self._ep.obs().copy()
        if not self.action_mask:
            return obs
        return with_action_mask(self.observation_spaces[agent], obs, not self._finished and agent in self._due_now())

    def state(self) -> np.ndarray:
        if self._ep.st is None:
            raise ValueError("state: call reset() before state()")
        return self._ep.state()

    def last(self, observe: bool = True) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self._ep.st is None:
            raise ValueError("last: call reset() before last()")
        return super().last(observe)

    def act(self, agent: str, action: Any) -> None:
        """`step(action)` for an explicit agent: raises if it is not `agent`'s turn."""
        if agent != self.agent_selection:
            raise ValueError(
                f"{agent}: it is not this agent's turn: slot {self._ep.slot} waits for {self.agent_selection!r} "
                f"(turn order this slot: {self._queue})"
            )
        self.step(action)

    def step(self, action: Any) -> None:
        if self._finished:
            if not self.agents:
                what = "before reset()" if self._ep.st is None else "every agent is done and removed"
                raise ValueError(f"step: no agent is left to act ({what}); call reset()")
            self._was_dead_step(action)
            return
        agent = self.agent_selection
        ep = self._ep
        used = agent in self._due_now()  # with every_slot, a turn that is not due is ignored
        # Check the action before anything changes: a rejected action leaves rewards, infos and
        # the sim state as they were, so a caller may catch the ValueError and retry.
        if agent == UAV:
            theta = check_heading(agent, action, self.action_spaces[UAV], self.box_actions)
        elif not used:
            pass  # every_slot: an action that will not be used is not read (any value, as in the parallel view)
        elif agent == ROUTER:
            scores = check_scores(agent, action, self.action_spaces[ROUTER], ep.num_gds)
        else:
            space, w = self.action_spaces[agent], self._spaces.num_ratios
            ratio_idx = check_expert(agent, action, space, w, self.box_actions)
        if self._rewarded:  # the last step delivered rewards: clear them
            for a in self.rewards:
                self.rewards[a] = 0.0
            self._rewarded = False
        self._cumulative_rewards[agent] = 0.0
        pending = self._pending
        if agent == UAV:
            n = ep.slot
            self._last_turn[UAV] = n
            res = ep.advance(theta)
            r = float(res.reward_B[0])
            for a in pending:
                pending[a] += r
            terminated, truncated = self._ended()
            end = terminated or truncated
            if end:
                self._finished = True
                ends = self.terminations if terminated else self.truncations
                for a in ends:
                    ends[a] = True
                self.agent_selection = self.agents[0]
                due: set[str] = set()
            else:
                self._queue, self._qi = self._slot_queue(ep.decision_slots[n + 1]), 0
                self.agent_selection = self._queue[0]
                due = self._due_now()
            rewards, cum = self.rewards, self._cumulative_rewards
            if not self.reward_at_turn:  # the team reward to every agent, now
                for a in rewards:
                    rewards[a] = r
                    cum[a] += r
            else:  # to the uav now (its own step); to everyone at the end
                for a in rewards if end else (UAV,):
                    rewards[a] = pending[a]
                    cum[a] += pending[a]
                    pending[a] = 0.0
            self._rewarded = True
            n1 = n + 1
            base, last = ep.info, self._last_turn
            self.infos = {
                a: {
                    **base,
                    "slots_since_last_turn": n1 - last[a],
                    "is_due": a in due,
                    "return_since_last_turn": pending[a] if self.reward_at_turn else cum[a],
                }
                for a in self.agents
            }
            return
        if not used:  # every_slot: a turn whose action is ignored earns nothing and changes nothing
            self._qi += 1
            self._next_in_queue()
            return
        if self.reward_at_turn:  # this agent's return since its last turn, delivered in its own step
            self.rewards[agent] = pending[agent]
            self._cumulative_rewards[agent] += pending[agent]
            self._rewarded = True
        pending[agent] = 0.0
        self._last_turn[agent] = ep.slot
        if agent == ROUTER:
            self._selected = ep.select(scores)
            self._ratio_idx = np.zeros(ep.num_gds, dtype=np.int64)
            if not self.every_slot:
                self._queue = ep.world.schedule.turn_order(ep.slot, self._selected)
            self._qi = 1
            changed = [a for a in self._queue[1:-1] if self._selected[self._expert_k[a]]]  # now due
        else:
            self._ratio_idx[self._expert_k[agent]] = ratio_idx
            self._qi += 1
            changed = []
        self._next_in_queue()
        infos = self.infos
        infos[agent] = {**infos[agent], "is_due": False, "return_since_last_turn": 0.0}
        for a in changed:
            infos[a] = {**infos[a], "is_due": True}

    def _due_now(self) -> set[str]:
        """Agents whose action is used before the world next advances, as far as known now (an
        expert is due once the router has selected its GD)."""
        rest = self._queue[self._qi :]
        if not self.every_slot:
            return {UAV, *rest}
        if not self._ep.is_decision():
            return {UAV}
        if ROUTER in rest:
            return {UAV, ROUTER}
        return {UAV, *(a for a in rest if a != UAV and self._selected[self._expert_k[a]])}

    def _next_in_queue(self) -> None:
        nxt = self._queue[self._qi]
        if nxt == UAV and self._ep.is_decision():  # the period's decision is complete: commit it before the uav looks
            self._ep.decide(self._selected, self._ratio_idx)
        self.agent_selection = nxt


raw_env = CoInferenceEnv


class _ForwardingOrderEnforcing(OrderEnforcingWrapper[str, np.ndarray, Any]):
    """PettingZoo's `OrderEnforcingWrapper` with the same checks, but the attributes every turn
    reads (`agents`, `agent_selection`, `rewards`, …) and `last()` are forwarded to the env in one
    hop instead of through two `__getattr__` layers each (about a quarter of an agent-turn)."""

    def _env(self, name: str) -> AECEnv[str, np.ndarray, Any]:
        if not self._has_reset:
            raise AttributeError(f"{name} cannot be accessed before reset")
        return self.env

    @property
    def agents(self) -> list[str]:
        return self._env("agents").agents

    @property
    def agent_selection(self) -> str:
        return self._env("agent_selection").agent_selection

    @property
    def rewards(self) -> dict[str, float]:
        return self._env("rewards").rewards

    @property
    def terminations(self) -> dict[str, bool]:
        return self._env("terminations").terminations

    @property
    def truncations(self) -> dict[str, bool]:
        return self._env("truncations").truncations

    @property
    def infos(self) -> dict[str, dict[str, Any]]:
        return self._env("infos").infos

    def last(self, observe: bool = True) -> tuple[np.ndarray | None, float, bool, bool, dict[str, Any]]:
        return self._env("agent_selection").last(observe)

    def render(self, mode: str | None = None) -> Any:
        """PettingZoo's check (reset first), then the env's `render(mode)`: `render()` renders in
        `render_mode`, `render(mode)` — the positional call RLlib's wrappers make — in `mode`."""
        if not self._has_reset:
            EnvLogger.error_render_before_reset()
        return self.env.render(mode)

    def __str__(self) -> str:
        return str(self.env)


def env(**kwargs: Any) -> AECEnv[str, np.ndarray, Any]:
    """The AEC env with PettingZoo's standard wrapper, `OrderEnforcingWrapper` (a subclass that
    forwards the per-turn reads in one hop; same checks). The action spaces are mixed, so neither
    the Box-only clip nor the Discrete-only assert wrapper applies — the raw env checks every
    action itself. Arguments: see `raw_env`."""
    return _ForwardingOrderEnforcing(CoInferenceEnv(**kwargs))


def parallel_env(**kwargs: Any) -> Any:
    """The parallel view (one step per slot); see `marl_uav.envs.parallel`."""
    return CoInferenceParallelEnv(**kwargs)


def joint_env(**kwargs: Any) -> Any:
    """The Gymnasium view with one centralised controller; see `marl_uav.envs.joint`."""
    return CoInferenceJointEnv(**kwargs)


class ClipHeading(BaseWrapper[str, np.ndarray, Any]):
    """Explicit heading repair for the `uav`: `mode="wrap"` maps any finite θ into [−π, π]
    (angles are periodic: same direction), `mode="clip"` clips it. NaN still raises. In the box
    view (`box_actions=True`) the heading value a (θ = π·a) is wrapped into / clipped to [−1, 1]."""

    def __init__(self, env: AECEnv[str, np.ndarray, Any], mode: Literal["wrap", "clip"] = "wrap") -> None:
        if mode not in ("wrap", "clip"):
            raise ValueError(f"ClipHeading: mode must be 'wrap' or 'clip', got {mode!r}")
        super().__init__(env)
        self.mode = mode
        self._bound = 1.0 if getattr(env.unwrapped, "box_actions", False) else math.pi

    def step(self, action: Any) -> None:
        if self.agent_selection == UAV and action is not None:
            a = np.asarray(action, dtype=np.float64)
            b = self._bound
            if np.all(np.isfinite(a)):
                if self.mode == "wrap":
                    a = np.where(np.abs(a) <= b, a, (a + b) % (2 * b) - b)
                action = np.clip(a, -b, b).astype(np.float32)
        super().step(action)
