"""Spaces of the co-inference envs, built from the config only, and the checks on actions.

Everything here is computed once per env from `World`/`ObsLayout` (which depend on the config
only), so spaces are cached objects and seeding them works as PettingZoo expects. The checks
turn a wrong action into a `ValueError` naming the agent, the expected space and what arrived;
they never clip (clipping is the explicit `ClipHeading` wrapper's job).

This module holds no physics: it maps actions to the simulator's inputs (heading, scores,
ratio index) and nothing else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from marl_uav.sim.observe import ObsLayout
from marl_uav.sim.schedule import ROUTER, UAV, expert_name
from marl_uav.sim.world import World

F32 = np.float32
HEADING_LOW = float(F32(-math.pi))
"""The heading bound as the float32 Box stores it (|float32(π)| is a hair above π)."""
HEADING_HIGH = float(F32(math.pi))


def agent_names(num_gds: int) -> tuple[str, ...]:
    """`uav`, `router`, `expert_0` … `expert_{K-1}`: fixed for every episode."""
    return (UAV, ROUTER, *(expert_name(k) for k in range(num_gds)))


def expert_bin(value: float, num_ratios: int) -> int:
    """Box-action expert value x ∈ [0, 1] → index into Ω: bin ⌊x·|Ω|⌋, with x = 1 in the last bin.

    |Ω| equal bins of [0, 1]: for Ω = {0, 0.2, 0.4, 0.55}, [0, .25) → 0, [.25, .5) → 1,
    [.5, .75) → 2, [.75, 1] → 3."""
    return min(int(value * num_ratios), num_ratios - 1)


class BoundedBox(spaces.Box):
    """A float Box with finite bounds whose `sample()` skips Gymnasium's generic per-interval
    masking: it draws `np_random.uniform(low, high)` exactly as `Box.sample` does for bounded
    coordinates (same generator calls, so the same values for the same seed — a test pins it),
    several times faster. Everything else is `gymnasium.spaces.Box`."""

    def __init__(self, low: np.ndarray, high: np.ndarray) -> None:
        super().__init__(np.asarray(low, dtype=F32), np.asarray(high, dtype=F32), dtype=F32)
        if not (np.all(np.isfinite(self.low)) and np.all(np.isfinite(self.high))):
            raise ValueError(f"BoundedBox needs finite bounds, got {self.low}..{self.high}")
        lo, hi = self.low.astype(np.float64), self.high.astype(np.float64)
        # Generator.uniform with array bounds is slow (~16 us); with equal bounds on every
        # coordinate the scalar form draws the same values (low + (high - low) * next_double).
        same = bool(np.all(lo == lo.flat[0]) and np.all(hi == hi.flat[0]))
        self._bounds: tuple[Any, Any] = (float(lo.flat[0]), float(hi.flat[0])) if same else (lo, hi)

    def sample(self, mask: None = None, probability: None = None) -> np.ndarray:
        if mask is not None or probability is not None:
            return super().sample(mask, probability)  # Gymnasium raises its own error
        lo, hi = self._bounds
        return self.np_random.uniform(low=lo, high=hi, size=self.shape).astype(F32)


def _box(low: np.ndarray, high: np.ndarray) -> spaces.Box:
    return BoundedBox(low, high)


@dataclass(frozen=True, eq=False)
class EnvSpaces:
    """Observation and action spaces per agent, and the global state space."""

    agents: tuple[str, ...]
    observation: dict[str, spaces.Box]
    action: dict[str, spaces.Space[Any]]
    state: spaces.Box
    box_actions: bool
    num_ratios: int

    @classmethod
    def build(cls, world: World, layout: ObsLayout, *, box_actions: bool, due_flag: bool = False) -> EnvSpaces:
        """`due_flag` appends one [0, 1] entry (the parallel env's `is_due`) to every observation."""
        k = world.num_gds
        names = agent_names(k)

        def with_flag(low: np.ndarray, high: np.ndarray) -> spaces.Box:
            if due_flag:
                low, high = np.append(low, 0.0), np.append(high, 1.0)
            return _box(low, high)

        obs: dict[str, spaces.Box] = {UAV: with_flag(layout.uav_low, layout.uav_high)}
        shared = with_flag(layout.obs_low, layout.obs_high)
        act: dict[str, spaces.Space[Any]] = {
            UAV: _box(np.array([-math.pi]), np.array([math.pi])),
            ROUTER: _box(np.zeros(k), np.ones(k)),
        }
        w = len(world.ratios_W)
        for name in names[2:]:
            # Each agent gets its own (equal) space object so each can be seeded on its own.
            obs[name] = _box(shared.low, shared.high)
            act[name] = _box(np.zeros(1), np.ones(1)) if box_actions else spaces.Discrete(w)
        obs[ROUTER] = shared
        return cls(
            agents=names,
            observation=obs,
            action=act,
            state=_box(layout.state_low, layout.state_high),
            box_actions=box_actions,
            num_ratios=w,
        )


def _bad(agent: str, space: spaces.Space[Any], what: str, action: Any) -> ValueError:
    return ValueError(f"{agent}: expected an action in {space} ({what}), got {action!r}")


def check_heading(agent: str, action: Any, space: spaces.Space[Any]) -> float:
    """A heading θ in [−π, π] (rad) of shape (1,) (a bare number is accepted too) → float."""
    if type(action) is np.ndarray and action.shape == (1,) and action.dtype.kind == "f":
        x = action[0]
    else:
        a = np.asarray(action) if action is not None else None
        if a is None or a.shape not in ((1,), ()):
            shape = None if a is None else a.shape
            raise _bad(agent, space, f"a heading of shape (1,), got shape {shape}", action)
        if a.dtype.kind not in "fiu":
            raise _bad(agent, space, f"a real-valued heading (rad), got dtype {a.dtype}", action)
        x = a.reshape(-1)[0]
    theta = float(x)
    if not HEADING_LOW <= theta <= HEADING_HIGH:  # False for NaN too
        kind = "NaN" if theta != theta else ("infinite" if math.isinf(theta) else "outside [-pi, pi]")
        raise _bad(agent, space, f"a finite heading in [-pi, pi] rad; this one is {kind}", action)
    return theta


def check_scores(agent: str, action: Any, space: spaces.Space[Any], num_gds: int) -> np.ndarray:
    """Router priority scores, shape (K,), finite → float64 (K,). Only their ranking matters."""
    a = np.asarray(action) if action is not None else None
    if a is None or a.shape != (num_gds,):
        shape = None if a is None else a.shape
        raise _bad(agent, space, f"{num_gds} priority scores, got shape {shape}", action)
    if a.dtype.kind not in "fiu":
        raise _bad(agent, space, f"real-valued priority scores, got dtype {a.dtype}", action)
    a = a.astype(np.float64, copy=False)
    if not np.all(np.isfinite(a)):
        raise _bad(agent, space, "finite priority scores (no NaN or infinity)", action)
    return a


def check_expert(agent: str, action: Any, space: spaces.Space[Any], num_ratios: int, box: bool) -> int:
    """An expert's ratio choice → index into Ω. Discrete: an integer in [0, |Ω|); box: a value in
    [0, 1] of shape (1,), binned by `expert_bin`."""
    if box:
        a = np.asarray(action) if action is not None else None
        if a is None or a.shape not in ((1,), ()):
            shape = None if a is None else a.shape
            raise _bad(agent, space, f"a value of shape (1,), got shape {shape}", action)
        if a.dtype.kind not in "fiu":
            raise _bad(agent, space, f"a real value in [0, 1], got dtype {a.dtype}", action)
        x = float(a.reshape(-1)[0])
        if not 0.0 <= x <= 1.0:
            raise _bad(agent, space, "a finite value in [0, 1] mapped to the ratio bins", action)
        return expert_bin(x, num_ratios)
    if isinstance(action, (bool, np.bool_)):
        raise _bad(agent, space, f"an integer ratio index in [0, {num_ratios})", action)
    if isinstance(action, (int, np.integer)):
        idx = int(action)
    elif isinstance(action, np.ndarray) and action.dtype.kind in "iu" and action.size == 1 and action.ndim <= 1:
        idx = int(action.reshape(-1)[0])
    else:
        raise _bad(agent, space, f"an integer ratio index in [0, {num_ratios})", action)
    if not 0 <= idx < num_ratios:
        raise _bad(agent, space, f"a ratio index in [0, {num_ratios}); this one is out of range", action)
    return idx
