"""Roll a team out through the batched simulator and keep what the metrics need.

The one evaluation loop: `reset` → per slot (`decide` at decision slots, `advance`), all B
episodes in lockstep. Nothing here computes physics; it only records the sim's `SlotResult`s,
per period (P) and per slot (N).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agents.base import TeamPolicy
from agents.flight_plans import declared_paths
from marl_uav.sim import World, advance, decide, reset
from marl_uav.sim.observe import declare_plan


@dataclass(frozen=True, eq=False)
class Rollout:
    """B episodes of one team. Period arrays are (B, P, K) and hold the period's end result."""

    seeds: tuple[int, ...]
    traj_BN2: np.ndarray
    samples_BPK: np.ndarray
    offloaded_BPK: np.ndarray
    """An attempt: selected with ω > 0."""
    upload_ok_BPK: np.ndarray
    correct_BPK: np.ndarray
    ce_BPK: np.ndarray
    ratio_BPK: np.ndarray
    """ω of the period's decision (0 when not selected; 0 in a period without a decision)."""
    reward_BN: np.ndarray
    reward_inference_BN: np.ndarray
    reward_deviation_BN: np.ndarray
    rate_BNK: np.ndarray
    returned_BN: np.ndarray

    @property
    def episodes(self) -> int:
        return len(self.seeds)


def rollout(world: World, team: TeamPolicy, seeds: Sequence[int], *, explore: bool = False) -> Rollout:
    """Run `team` on the episodes `seeds` (one batch). The team is not reset here."""
    st = reset(world, seeds)
    paths = declared_paths(team, st.batch)
    if paths is not None:  # a heading that flies a declared plan (`agents.flight_plans`)
        declare_plan(world, st, paths)
    b, k, n = st.batch, world.num_gds, world.num_slots
    sch = world.schedule
    p = sch.num_periods
    per = {name: np.zeros((b, p, k), dtype=bool) for name in ("offloaded", "ok", "correct")}
    ce = np.zeros((b, p, k))
    ratio = np.zeros((b, p, k))
    rew, rew_i, rew_d = np.zeros((b, n)), np.zeros((b, n)), np.zeros((b, n))
    rate = np.zeros((b, n, k))
    returned = np.zeros((b, n), dtype=bool)
    while st.slot < n:
        slot = st.slot
        period = sch.period_of(slot)
        if sch.is_decision(slot):
            selected, idx = team.decide(world, st, explore=explore)
            decide(world, st, selected, idx)
            ratio[:, period] = world.ratios_W[st.ratio_idx_BK] * st.selected_BK
        res = advance(world, st, np.asarray(team.heading(world, st, explore=explore), dtype=np.float64))
        rew[:, slot], rew_i[:, slot], rew_d[:, slot] = res.reward_B, res.reward_inference_B, res.reward_deviation_B
        rate[:, slot] = res.rate_BK
        returned[:, slot] = res.returned_B
        if res.period_end:
            per["offloaded"][:, period] = res.offloaded_BK
            per["ok"][:, period] = res.upload_ok_BK
            per["correct"][:, period] = res.correct_BK
            ce[:, period] = res.ce_BK
    return Rollout(
        seeds=tuple(int(s) for s in seeds),
        traj_BN2=st.traj_BN2.copy(),
        samples_BPK=st.samples_BPK.copy(),
        offloaded_BPK=per["offloaded"],
        upload_ok_BPK=per["ok"],
        correct_BPK=per["correct"],
        ce_BPK=ce,
        ratio_BPK=ratio,
        reward_BN=rew,
        reward_inference_BN=rew_i,
        reward_deviation_BN=rew_d,
        rate_BNK=rate,
        returned_BN=returned,
    )
