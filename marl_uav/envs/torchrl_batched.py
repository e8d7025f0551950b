"""A batched TorchRL environment over the simulator: B episodes in lockstep as one `EnvBase`.

# Env card

`CoInferenceTorchRLEnv(scenario=None, *, config_path=None, overrides=None, split=None,
table=None, num_envs=8, seed=None, observe_entropy=None, reward_at_turn=True, device="cpu")` — the simulator's batched
core (`marl_uav.sim`: `reset`, `decide`, `advance`, the observations) behind TorchRL's
multi-agent conventions, with no PettingZoo in between. One `step` is one slot of all B
episodes; every episode has N slots, so all B end together (`done` after N steps).

**Groups** (`env.group_map`, TorchRL's MARL layout: one sub-tensordict per group, agents on the
dimension after the batch): `uav` (1 agent), `router` (1 agent), `experts` (K agents, expert k
for GD k).

Keys (B episodes, n_g agents in group g, K GDs):

- `(uav, observation)` (B, 1, uav_dim): o[n] ⊕ ξ ⊕ ω (`marl_uav.sim.uav_observation`);
  `(router, observation)` (B, 1, obs_dim) and `(experts, observation)` (B, K, obs_dim): o[n]
  (`marl_uav.sim.observation`), the same for the router and every expert.
- `(g, mask)` (B, n_g) bool: the agent is *due*, its action in this step is used — `uav` always,
  `router` and `experts` at a decision slot.
- `(experts, selected)` (B, K) bool: ξ of the current period; after a decision step, which
  experts' actions were used (mask ∧ selected).
- `(uav, action)` (B, 1, 1): heading θ ∈ [−π, π] (rad). `(router, action)` (B, 1, K): priority
  scores ∈ [0, 1], the top U offload (ties to the lower index, the sim's `top_u`).
  `(experts, action)` (B, K) int: ratio index into Ω (`Categorical(|Ω|)`), used for the
  selected GDs only.
- `(g, reward)` (B, n_g, 1): each agent's reward for this step (see Rewards).
- `done` / `terminated` (B, 1) and `(g, done)` / `(g, terminated)` (B, n_g, 1): after the N-th
  slot; `truncated` never.

**Rewards and masks.** The reward is the team's (the problem is cooperative, like VMAS's shared
reward): r[n] = −Σ_k CE_k·[n ends a period] − λ·‖q[n] − q_ref[n]‖². The masks say which steps
carry a decision of that group: train the router on its masked steps and each expert on the
steps where it was due *and* selected, so no group learns from actions the sim ignored.
`reward_at_turn=True` (the default, the parallel and AEC views' rule): an agent is rewarded in
the steps that used its action — the return it earned since its previous used action, this
slot included (the uav r[n] every slot; the router at each decision slot; an expert when its GD
was selected) — and 0 in every other step; at the last step every agent gets what it has left,
so each agent's rewards add up to the episode return, and a library that filters by the masks
sees every decision's return (one decision late: a period's inference reward is known only at
its end, so it arrives at the next decision). `reward_at_turn=False`: r[n] to every agent at
every step (then the masked router and expert steps carry only the deviation term; use GAE over
the whole series).

**Actions are checked, never clipped**: a non-finite or out-of-range heading or score, or a ratio
index outside Ω for a selected GD, is a `ValueError` naming the group, the expected range and
what arrived, and the step changes nothing. Actions of agents that are not due are ignored.

**Seeding.** `set_seed(s)` (or `seed=s`) starts the episode-seed stream `stream(s,
"torchrl_episodes")`; each reset draws B episode seeds from it (`env.episode_seeds`), and an
episode with seed e is the same episode as `marl_uav.parallel_env().reset(seed=e)` under the same
actions (tested, reward for reward, for every agent and both `reward_at_turn` modes). All B
episodes reset together (`_reset` must be all or nothing: they are in lockstep).

Compared with `PettingZooWrapper(marl_uav.parallel_env())`: no per-agent dict traffic and one
numpy call per slot for all B episodes (`marl-uav bench --section env` measures both).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from marl_uav.config import ScenarioConfig
from marl_uav.envs.episode import EnvSource, check_flag, check_source, open_episode
from marl_uav.envs.spaces import check_action_array
from marl_uav.memory import check_memory
from marl_uav.sim import World, advance, decide, observation, reset, uav_observation
from marl_uav.sim.observe import ObsLayout
from marl_uav.sim.offload import top_u
from marl_uav.sim.rng import check_seed, stream
from marl_uav.sim.schedule import expert_name

if TYPE_CHECKING:
    from typing_extensions import Unpack

GROUPS = ("uav", "router", "experts")


class CoInferenceTorchRLEnv(EnvBase):
    """The batched TorchRL env; see the module docstring (its env card)."""

    batch_locked = True

    def __init__(
        self,
        scenario: ScenarioConfig | None = None,
        *,
        num_envs: int = 8,
        seed: int | None = None,
        observe_entropy: bool | None = None,
        reward_at_turn: bool = True,
        device: str | torch.device = "cpu",
        **source: Unpack[EnvSource],
    ) -> None:
        check_source(type(self).__name__, source)
        self.reward_at_turn = check_flag("reward_at_turn", reward_at_turn)
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs: expected a positive integer (episodes in lockstep), got {num_envs!r}")
        ep = open_episode(type(self).__name__, scenario, source, observe_entropy)
        self.world, self.layout, cfg = ep.world, ep.layout, ep.scenario
        _check_batch_fits(self.world, self.layout, int(num_envs))
        super().__init__(batch_size=torch.Size([int(num_envs)]), device=device)
        k = self.world.num_gds
        self.num_gds, self.max_offload = k, cfg.offload.max_offload
        self.num_ratios = len(self.world.ratios_W)
        self.group_map = {"uav": ["uav"], "router": ["router"], "experts": [expert_name(i) for i in range(k)]}
        self._st: Any = None
        self._pending: dict[str, np.ndarray] = {}  # group → (B, n_g): return earned, not yet delivered
        self._episode_rng: np.random.Generator | None = None
        self.episode_seeds: list[int] = []
        self._make_specs()
        if seed is not None:
            self.set_seed(seed)

    # -- specs --------------------------------------------------------------------------------
    def _make_specs(self) -> None:
        b, k, dev = self.batch_size[0], self.num_gds, self.device
        lay = self.layout
        n = {"uav": 1, "router": 1, "experts": k}

        def box(low: np.ndarray, high: np.ndarray, agents: int) -> Bounded:
            lo = torch.as_tensor(low, dtype=torch.float32).expand(b, agents, len(low))
            hi = torch.as_tensor(high, dtype=torch.float32).expand(b, agents, len(high))
            return Bounded(low=lo.clone(), high=hi.clone(), shape=lo.shape, dtype=torch.float32, device=dev)

        def flag(*shape: int) -> Categorical:
            return Categorical(n=2, shape=torch.Size(shape), dtype=torch.bool, device=dev)

        obs = {
            "uav": {"observation": box(lay.uav_low, lay.uav_high, 1), "mask": flag(b, 1)},
            "router": {"observation": box(lay.obs_low, lay.obs_high, 1), "mask": flag(b, 1)},
            "experts": {"observation": box(lay.obs_low, lay.obs_high, k), "mask": flag(b, k), "selected": flag(b, k)},
        }
        self.observation_spec = Composite(
            {g: Composite(v, shape=(b, n[g])) for g, v in obs.items()}, shape=(b,), device=dev
        )
        self.action_spec = Composite(
            {
                "uav": Composite({"action": box(np.array([-math.pi]), np.array([math.pi]), 1)}, shape=(b, 1)),
                "router": Composite({"action": box(np.zeros(k), np.ones(k), 1)}, shape=(b, 1)),
                "experts": Composite(
                    {"action": Categorical(n=self.num_ratios, shape=(b, k), dtype=torch.int64, device=dev)},
                    shape=(b, k),
                ),
            },
            shape=(b,),
            device=dev,
        )
        self.reward_spec = Composite(
            {
                g: Composite(
                    {"reward": Unbounded(shape=(b, n[g], 1), dtype=torch.float32, device=dev)}, shape=(b, n[g])
                )
                for g in GROUPS
            },
            shape=(b,),
            device=dev,
        )
        done = {key: flag(b, 1) for key in ("done", "terminated", "truncated")}
        for g in GROUPS:
            done[g] = Composite({key: flag(b, n[g], 1) for key in ("done", "terminated", "truncated")}, shape=(b, n[g]))
        self.done_spec = Composite(done, shape=(b,), device=dev)

    # -- seeding and reset ----------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            self._episode_rng = np.random.default_rng()
            return
        self._episode_rng = stream(check_seed(seed, "set_seed"), "torchrl_episodes")

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        if tensordict is not None and "_reset" in tensordict.keys():
            part = tensordict.get("_reset").reshape(-1)
            if not (bool(part.all()) or not bool(part.any())):
                raise ValueError(
                    "_reset: the B episodes run in lockstep and reset together; expected all or none, "
                    f"got {int(part.sum())} of {part.numel()}"
                )
            if not bool(part.any()) and self._st is not None:  # none asked: the episodes go on
                return self._observe(done=self._st.slot >= self.world.num_slots)
        if self._episode_rng is None:
            self._set_seed(None)
        assert self._episode_rng is not None
        b = self.batch_size[0]
        self.episode_seeds = [int(s) for s in self._episode_rng.integers(0, 2**63 - 1, size=b)]
        self._st = reset(self.world, self.episode_seeds)
        self._pending = {g: np.zeros((b, len(agents))) for g, agents in self.group_map.items()}
        out = self._observe(done=False)
        return out

    # -- step -----------------------------------------------------------------------------------
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self._st is None:
            raise RuntimeError("step: reset the env first")
        st, world = self._st, self.world
        if st.slot >= world.num_slots:
            raise ValueError("step: the episodes are over (done); call reset()")
        b, k = self.batch_size[0], self.num_gds
        # every group's action is checked before anything changes (`check_action_array`)
        theta_B = check_action_array(
            "uav",
            _action(tensordict, "uav"),
            f"headings of shape ({b}, 1, 1)",
            shapes=((b, 1, 1), (b, 1), (b,)),
            low=-math.pi,
            high=math.pi,
        )
        plan = None
        if world.schedule.is_decision(st.slot):
            scores_BK = check_action_array(
                "router",
                _action(tensordict, "router"),
                f"scores of shape ({b}, 1, {k})",
                shapes=((b, 1, k), (b, k)),
                low=0.0,
                high=1.0,
            ).reshape(b, k)
            idx_BK = check_action_array(
                "experts",
                _action(tensordict, "experts"),
                f"ratio indices of shape ({b}, {k})",
                shapes=((b, k), (b, 1, k)),
                integer=True,
            ).reshape(b, k)
            selected_BK = top_u(scores_BK, self.max_offload)
            bad = selected_BK & ((idx_BK < 0) | (idx_BK >= self.num_ratios))
            if bad.any():
                raise ValueError(
                    f"experts: a selected GD's ratio index must be in [0, {self.num_ratios - 1}] (|Ω| = "
                    f"{self.num_ratios}), got {idx_BK[bad][:4].tolist()}"
                )
            plan = (selected_BK, np.where(selected_BK, idx_BK, 0).astype(np.int64))
        if plan is not None:  # every check passed: now the state changes
            decide(world, st, plan[0], plan[1])
        res = advance(world, st, theta_B)
        out = self._observe(done=bool(res.done))
        used = None if plan is None else plan[0]
        for g, r_Bn in self._rewards(res.reward_B, used, bool(res.done)).items():
            out.set((g, "reward"), torch.as_tensor(r_Bn, dtype=torch.float32, device=self.device).unsqueeze(-1))
        return out

    def _rewards(self, r_B: np.ndarray, selected_BK: np.ndarray | None, done: bool) -> dict[str, np.ndarray]:
        """Each group's (B, n_g) reward for the slot just played with team reward `r_B`:
        `reward_at_turn` pays each agent, in the steps that used its action (`selected_BK` at a
        decision slot, None elsewhere), its return since its previous used action, and everyone
        the rest at the end; otherwise r[n] to everyone."""
        if not self.reward_at_turn:
            return {g: np.repeat(r_B[:, None], p.shape[1], axis=1) for g, p in self._pending.items()}
        b = r_B.shape[0]
        decision = selected_BK is not None
        used = {
            "uav": np.ones((b, 1), dtype=bool),
            "router": np.full((b, 1), decision),
            "experts": selected_BK if selected_BK is not None else np.zeros((b, self.num_gds), dtype=bool),
        }
        out = {}
        for g, pending in self._pending.items():
            pending += r_B[:, None]
            paid = np.ones_like(pending, dtype=bool) if done else used[g]
            out[g] = np.where(paid, pending, 0.0)
            pending[paid] = 0.0
        return out

    def _observe(self, *, done: bool) -> TensorDictBase:
        st, world, dev = self._st, self.world, self.device
        b, k = self.batch_size[0], self.num_gds
        o_BD = observation(world, st)
        u_BD = uav_observation(world, st, o_BD)
        due = (not done) and world.schedule.is_decision(st.slot)
        o = torch.as_tensor(o_BD, device=dev)

        def flags(value: bool, *shape: int) -> torch.Tensor:
            return torch.full(shape, value, dtype=torch.bool, device=dev)

        def group(n: int, **fields: torch.Tensor) -> TensorDict:
            return TensorDict(fields, batch_size=(b, n), device=dev)

        out = TensorDict(
            {
                "uav": group(1, observation=torch.as_tensor(u_BD, device=dev).unsqueeze(1), mask=flags(True, b, 1)),
                "router": group(1, observation=o.unsqueeze(1).clone(), mask=flags(due, b, 1)),
                "experts": group(
                    k,
                    observation=o.unsqueeze(1).expand(b, k, o.shape[-1]).clone(),
                    mask=flags(due, b, k),
                    selected=torch.as_tensor(st.selected_BK.copy(), dtype=torch.bool, device=dev),
                ),
                "done": flags(done, b, 1),
                "terminated": flags(done, b, 1),
                "truncated": flags(False, b, 1),
            },
            batch_size=self.batch_size,
            device=dev,
        )
        for g, agents in self.group_map.items():
            n = len(agents)
            out.set((g, "done"), flags(done, b, n, 1))
            out.set((g, "terminated"), flags(done, b, n, 1))
            out.set((g, "truncated"), flags(False, b, n, 1))
        return out


def _check_batch_fits(world: World, layout: ObsLayout, b: int) -> None:
    """ConfigError (`marl_uav.memory.check_memory`, naming `num_envs`) before the specs and the
    B episodes are allocated: per episode the sim's state (measured on one) and about six float32
    copies of every group's observation and action (the specs' bounds, a step's tensordicts)."""
    k = world.num_gds
    state = sum(v.nbytes for v in vars(reset(world, [0])).values() if isinstance(v, np.ndarray))
    per_episode = state + 4 * 6 * (layout.uav_dim + layout.obs_dim * (1 + k) + 3 * k + 8)
    check_memory(b * per_episode, "torchrl_env", f"{b} episodes in lockstep", f"num_envs={b}")


def _action(td: TensorDictBase, group: str) -> Any:
    """The step's `(group, "action")`, or a `ValueError` naming the missing key."""
    value = td.get((group, "action"), None)
    if value is None:
        raise ValueError(
            f"{group}: the step's tensordict has no ({group!r}, 'action') entry; every group acts each step"
        )
    return value
