"""Drive the PettingZoo AEC env with `Agent`s, and let batched parts act as `Agent`s.

* `run_aec_episode(env, agents, seed)` — one episode of the AEC env (`marl_uav.env()` or
  `raw_env`), each agent id acting through its `Agent`; returns per-slot records, the total
  team reward and the episode's metrics (`AECEpisode.metrics`: accuracy, offload share, d_dev, …).
* `PartAgent` — one batched part (HeadingPart / RouterPart / ExpertPart) as the `Agent` of one
  agent id: it reads the env's `World` and the sim's `BatchState` (B = 1) through
  `env.unwrapped.world` / `.sim_state`, so heuristics that need privileged state (rates,
  entropies, labels) can drive the AEC env.
* `team_agents(env, team)` — an `Agent` per agent id from a whole team: a `ComposedTeam`
  becomes three kinds of `PartAgent` (mixable with learned agents); any other `TeamPolicy`
  (e.g. the genie) decides the period once at the router's turn and hands the result to the
  experts.

Nothing here computes physics: the env runs the sim.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.base import Agent, ComposedTeam, ExpertPart, HeadingPart, RouterPart, TeamPolicy
from marl_uav.sim.offload import top_u
from marl_uav.sim.schedule import ROUTER, UAV, expert_name
from marl_uav.sim.state import BatchState
from marl_uav.sim.world import World


def rank_scores(scores_K: np.ndarray) -> np.ndarray:
    """Scores in [0, 1] with the same top-U (ties to the lower index, as sim `top_u`): the
    router's action space is Box(0, 1, (K,)) while a part's scores may be any reals."""
    k = len(scores_K)
    order = np.argsort(-np.asarray(scores_K, dtype=np.float64), kind="stable")
    out = np.empty(k, dtype=np.float32)
    out[order] = 1.0 - np.arange(k, dtype=np.float32) / max(k, 1)
    return out


@dataclass
class _Pending:
    """The current period's router selection, shared between a team's router and experts."""

    slot: int = -1
    selected_K: np.ndarray | None = None
    ratio_idx_K: np.ndarray | None = None


def sim_of(env: Any) -> tuple[World, BatchState]:
    u = env.unwrapped
    return u.world, u.sim_state


@dataclass
class PartAgent:
    """A batched part acting as the `Agent` of `agent_id` (`uav`, `router` or `expert_k`) in `env`.

    Actions are the env's: `uav` → array([θ]) (float64, so the AEC and batched paths fly the same
    numbers), `router` → (K,) scores in [0, 1] ranked like the part's, `expert_k` → an int index
    into Ω. An expert's part sees the selection of the router agent sharing its `pending`
    (`team_agents` wires it); alone it sees only its own GD selected."""

    env: Any
    agent_id: str
    part: Any
    pending: _Pending = field(default_factory=_Pending)

    def __post_init__(self) -> None:
        possible = list(self.env.unwrapped.possible_agents)
        if self.agent_id not in possible:
            raise ValueError(f"PartAgent.agent_id: {self.agent_id!r} is not an agent of the env ({possible})")
        need = "heading" if self.agent_id == UAV else ("scores" if self.agent_id == ROUTER else "ratio_indices")
        if not callable(getattr(self.part, need, None)):
            raise ValueError(f"PartAgent: the part for {self.agent_id!r} must have .{need}(...)")

    def reset(self, seed: int) -> None:
        reset = getattr(self.part, "reset", None)
        if reset is not None:
            reset(seed)

    def act(self, observation: np.ndarray, *, explore: bool) -> Any:
        world, st = sim_of(self.env)
        if self.agent_id == UAV:
            theta = np.asarray(self.part.heading(world, st, explore=explore), dtype=np.float64).reshape(-1)
            return theta[:1].copy()
        if self.agent_id == ROUTER:
            scores = np.asarray(self.part.scores(world, st, explore=explore), dtype=np.float64).reshape(-1)
            self.pending.slot = st.slot
            self.pending.selected_K = top_u(scores[None], world.cfg.offload.max_offload)[0]
            self.pending.ratio_idx_K = None
            return rank_scores(scores)
        k = int(self.agent_id.rsplit("_", 1)[1])
        p = self.pending
        if p.slot == st.slot and p.selected_K is not None:
            if p.ratio_idx_K is not None:  # the experts' part answered this period (once, as batched)
                return int(p.ratio_idx_K[k])
            selected = p.selected_K.copy()
        else:
            selected = np.zeros(world.num_gds, dtype=bool)
        selected[k] = True  # an expert acts only when its GD is selected
        idx = np.asarray(self.part.ratio_indices(world, st, selected[None], explore=explore)).reshape(-1)
        if p.slot == st.slot and p.selected_K is not None:
            p.ratio_idx_K = idx.copy()
        return int(idx[k])


@dataclass
class _TeamRouter:
    env: Any
    team: TeamPolicy
    pending: _Pending

    def reset(self, seed: int) -> None:
        self.team.reset(seed)

    def act(self, observation: np.ndarray, *, explore: bool) -> Any:
        world, st = sim_of(self.env)
        sel, idx = self.team.decide(world, st, explore=explore)
        self.pending.slot, self.pending.selected_K, self.pending.ratio_idx_K = st.slot, sel[0], idx[0]
        # The team's picks first; if it picks fewer than U the env tops up with ω = 0 experts
        # (no attempt, the same outcome).
        return rank_scores(sel[0].astype(np.float64))


@dataclass
class _TeamExpert:
    env: Any
    k: int
    pending: _Pending

    def act(self, observation: np.ndarray, *, explore: bool) -> Any:
        _, st = sim_of(self.env)
        if self.pending.slot != st.slot or self.pending.selected_K is None or self.pending.ratio_idx_K is None:
            raise RuntimeError(f"expert_{self.k}: acted before the team's router decided this period")
        return int(self.pending.ratio_idx_K[self.k]) if self.pending.selected_K[self.k] else 0


@dataclass
class _TeamUAV:
    env: Any
    team: TeamPolicy

    def act(self, observation: np.ndarray, *, explore: bool) -> Any:
        world, st = sim_of(self.env)
        return np.asarray(self.team.heading(world, st, explore=explore), dtype=np.float64).reshape(-1)[:1].copy()


def part_agents(env: Any, heading: HeadingPart, router: RouterPart, experts: ExpertPart) -> dict[str, Agent]:
    """`PartAgent`s for every agent id from three parts (the experts share the router's selection)."""
    pending = _Pending()
    k = env.unwrapped.world.num_gds
    out: dict[str, Agent] = {
        UAV: PartAgent(env, UAV, heading, pending),
        ROUTER: PartAgent(env, ROUTER, router, pending),
    }
    for i in range(k):
        out[expert_name(i)] = PartAgent(env, expert_name(i), experts, pending)
    return out


def team_agents(env: Any, team: TeamPolicy) -> dict[str, Agent]:
    """An `Agent` per agent id for a whole team (see the module docstring)."""
    if isinstance(team, ComposedTeam):
        return part_agents(env, team.heading_part, team.router, team.experts)
    pending = _Pending()
    k = env.unwrapped.world.num_gds
    out: dict[str, Agent] = {UAV: _TeamUAV(env, team), ROUTER: _TeamRouter(env, team, pending)}
    for i in range(k):
        out[expert_name(i)] = _TeamExpert(env, i, pending)
    return out


@dataclass(frozen=True, eq=False)
class AECEpisode:
    """What one AEC episode did, slot by slot (from the `uav` info after each advance), and its
    metrics (`metrics`: the evaluation's definitions, docs/evaluation.md, for this one episode)."""

    seed: int
    slots: list[dict[str, Any]]
    total_reward: float
    """Σ_n r[n], the team reward summed over the slots."""
    num_periods: int = 0
    """P, the mission's sync periods (each gives every GD one task)."""

    @property
    def metrics(self) -> dict[str, float]:
        """The episode's metrics: `accuracy` (correct / tasks, P·K tasks), `offload_share`
        (attempts / tasks), `upload_ok_share` (successful uploads / attempts; NaN without an
        attempt), `d_dev_m` (sqrt of the mean ‖q[n] − q_ref[n]‖², m), `reward` (Σ r[n]) and its
        terms `reward_inference`, `reward_deviation`."""
        correct = np.sum([s["correct"] for s in self.slots], axis=0)
        offloaded = np.sum([s["offloaded"] for s in self.slots], axis=0)
        ok = np.sum([s["upload_ok"] for s in self.slots], axis=0)
        tasks = self.num_periods * len(correct)
        attempts = float(offloaded.sum())
        return {
            "accuracy": float(correct.sum()) / tasks,
            "offload_share": attempts / tasks,
            "upload_ok_share": float(ok.sum()) / attempts if attempts else float("nan"),
            "d_dev_m": float(np.sqrt(np.mean([s["deviation_sq"] for s in self.slots]))),
            "reward": self.total_reward,
            "reward_inference": float(sum(s["reward_inference"] for s in self.slots)),
            "reward_deviation": float(sum(s["reward_deviation"] for s in self.slots)),
        }

    @property
    def trajectory_N2(self) -> np.ndarray:
        return np.stack([s["uav_xy"] for s in self.slots])

    @property
    def rewards_N(self) -> np.ndarray:
        return np.array([s["reward"] for s in self.slots])


def run_aec_episode(env: Any, agents: Mapping[str, Agent], seed: int, *, explore: bool = False) -> AECEpisode:
    """Reset `env` with `seed` (and every agent having `reset(seed)`), play one episode with each
    agent id acting through `agents[id]`, and return the per-slot records."""
    missing = [a for a in env.unwrapped.possible_agents if a not in agents]
    if missing:
        raise ValueError(f"run_aec_episode: no Agent for {missing}")
    env.reset(seed=seed)
    seen: set[int] = set()
    for agent in agents.values():
        reset = getattr(agent, "reset", None)
        if reset is not None and id(agent) not in seen:
            seen.add(id(agent))
            reset(seed)
    u = env.unwrapped
    slots: list[dict[str, Any]] = []
    for agent_id in env.agent_iter():
        _, _, term, trunc, _ = env.last()
        if term or trunc:
            env.step(None)
            continue
        action = agents[agent_id].act(env.observe(agent_id), explore=explore)
        env.step(action)
        if agent_id == UAV:
            info = u.infos[UAV]
            slots.append(
                {
                    "slot": int(info["slot"]),
                    "uav_xy": np.asarray(info["uav_xy"], dtype=np.float64).copy(),
                    "reward": float(u.rewards[UAV]),
                    "reward_inference": float(info["reward_inference"]),
                    "reward_deviation": float(info["reward_deviation"]),
                    "deviation_sq": float(info["deviation_sq"]),
                    "rate_bps": np.asarray(info["rate_bps"]).copy(),
                    "offloaded": np.asarray(info["offloaded"]).copy(),
                    "upload_ok": np.asarray(info["upload_ok"]).copy(),
                    "correct": np.asarray(info["correct"]).copy(),
                }
            )
    total = float(sum(s["reward"] for s in slots))
    return AECEpisode(seed=int(seed), slots=slots, total_reward=total, num_periods=u.world.schedule.num_periods)
