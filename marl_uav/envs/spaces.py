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
from collections.abc import Mapping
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
    """Box-action expert value x ∈ [−1, 1] → index into Ω: bin ⌊(x + 1)/2·|Ω|⌋, x = 1 in the last bin.

    |Ω| equal bins of [−1, 1]: for Ω = {0, 0.2, 0.4, 0.55}, [−1, −.5) → 0, [−.5, 0) → 1,
    [0, .5) → 2, [.5, 1] → 3."""
    return min(int((value + 1.0) * 0.5 * num_ratios), num_ratios - 1)


def heading_of(value: float) -> float:
    """Box-action heading value a ∈ [−1, 1] → θ = π·a (rad)."""
    return math.pi * value


def common_range(*boxes: tuple[np.ndarray, np.ndarray]) -> tuple[float, float]:
    """One (low, high) for every entry of every given vector: low = min(0, all lows), high =
    max(1, all highs). The box view declares every observation on this range, so SuperSuit's
    padding (zeros) and agent indicator (the space's high) stay inside the declared space."""
    lo = min(0.0, *(float(np.min(b[0])) for b in boxes))
    hi = max(1.0, *(float(np.max(b[1])) for b in boxes))
    return lo, hi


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
        """`due_flag` puts one [0, 1] entry (the parallel env's `is_due`) first in every observation
        (index 0 for every agent, also after SuperSuit's padding). `box_actions` gives every
        agent a Box(−1, 1) action and declares every observation (and the state) on one common
        range (`common_range`); the values themselves are the same as without it."""
        k = world.num_gds
        names = agent_names(k)
        uav_lo, uav_hi = layout.uav_low, layout.uav_high
        obs_lo, obs_hi = layout.obs_low, layout.obs_high
        st_lo, st_hi = layout.state_low, layout.state_high
        flag_lo, flag_hi = 0.0, 1.0
        if box_actions:
            lo, hi = common_range((uav_lo, uav_hi), (obs_lo, obs_hi), (st_lo, st_hi))
            uav_lo, uav_hi = np.full_like(uav_lo, lo), np.full_like(uav_hi, hi)
            obs_lo, obs_hi = np.full_like(obs_lo, lo), np.full_like(obs_hi, hi)
            st_lo, st_hi = np.full_like(st_lo, lo), np.full_like(st_hi, hi)
            flag_lo, flag_hi = lo, hi  # lo <= 0 and hi >= 1: the flag's {0, 1} fits

        def with_flag(low: np.ndarray, high: np.ndarray) -> spaces.Box:
            if due_flag:
                low, high = np.concatenate([[flag_lo], low]), np.concatenate([[flag_hi], high])
            return _box(low, high)

        obs: dict[str, spaces.Box] = {UAV: with_flag(uav_lo, uav_hi)}
        shared = with_flag(obs_lo, obs_hi)
        w = len(world.ratios_W)
        act: dict[str, spaces.Space[Any]]
        if box_actions:
            act = {UAV: _box(-np.ones(1), np.ones(1)), ROUTER: _box(-np.ones(k), np.ones(k))}
        else:
            act = {UAV: _box(np.array([-math.pi]), np.array([math.pi])), ROUTER: _box(np.zeros(k), np.ones(k))}
        for name in names[2:]:
            # Each agent gets its own (equal) space object so each can be seeded on its own.
            obs[name] = _box(shared.low, shared.high)
            act[name] = _box(-np.ones(1), np.ones(1)) if box_actions else spaces.Discrete(w)
        obs[ROUTER] = shared
        return cls(
            agents=names,
            observation=obs,
            action=act,
            state=_box(st_lo, st_hi),
            box_actions=box_actions,
            num_ratios=w,
        )


def _bad(agent: str, space: spaces.Space[Any], what: str, action: Any) -> ValueError:
    return ValueError(f"{agent}: expected an action in {space} ({what}), got {action!r}")


def _shown(action: Any) -> str:
    """What arrived, on one line: an array's first entries, anything else its repr (cut)."""
    if isinstance(action, np.ndarray):
        more = "…" if action.size > 4 else ""
        return f"{action.reshape(-1)[:4].tolist()}{more}"
    text = " ".join(repr(action).split())
    return text if len(text) <= 200 else text[:180] + f"… ({len(text)} characters)"


def check_action_array(
    agent: str,
    action: Any,
    expected: str,
    *,
    shapes: tuple[tuple[int, ...], ...],
    low: float | None = None,
    high: float | None = None,
    integer: bool = False,
) -> np.ndarray:
    """The one check of an action array, before any state changes (every view calls it for its
    batched or vector actions; the AEC view's `check_heading` / `check_scores` / `check_expert`
    apply the same rules to one agent's action): present, real-valued (not bool, complex or
    string; with `integer`, an integer dtype — a float ratio index is refused, not truncated),
    of one of `shapes`, finite, in [low, high] (float32 rounding
    of the bounds allowed). Returns it flat, float64 (int64 with `integer`); else one-line
    `ValueError` naming `agent`, `expected` and what arrived."""
    if action is None:
        raise ValueError(f"{agent}: expected {expected}, got no action (None)")
    if hasattr(action, "detach") and hasattr(action, "cpu"):  # a torch tensor, without importing torch
        t = action.detach().cpu()
        action = (t.double() if t.is_floating_point() else t).numpy()  # bfloat16 has no numpy dtype
    a = np.asarray(action)
    kinds = "iu" if integer else "fiu"
    if a.dtype.kind not in kinds:
        kind = "integer" if integer else "real-valued"
        raise ValueError(f"{agent}: expected {expected} ({kind}), got dtype {a.dtype}: {_shown(a)}")
    if a.shape not in shapes:
        raise ValueError(f"{agent}: expected {expected}, got shape {a.shape}: {_shown(a)}")
    flat = a.reshape(-1).astype(np.int64 if integer else np.float64)
    if low is not None and high is not None:
        tol = 0.0 if integer else 1e-6 * max(1.0, abs(low), abs(high))
        ok = (flat >= low - tol) & (flat <= high + tol)  # False for NaN too
        if not ok.all():
            raise ValueError(
                f"{agent}: expected {expected}, finite and in [{low:g}, {high:g}]; got {flat[~ok][:4].tolist()}"
            )
    elif not integer and not np.all(np.isfinite(flat)):
        raise ValueError(f"{agent}: expected {expected}, finite (no NaN or infinity); got {_shown(a)}")
    return flat


def check_heading(agent: str, action: Any, space: spaces.Space[Any], box: bool = False) -> float:
    """A heading θ in [−π, π] (rad) of shape (1,) (a bare number is accepted too) → float; with
    `box`, a value a in [−1, 1] → θ = π·a."""
    if type(action) is np.ndarray and action.shape == (1,) and action.dtype.kind == "f":
        x = action[0]
    else:
        a = np.asarray(action) if action is not None else None
        if a is None or a.shape not in ((1,), ()):
            shape = None if a is None else a.shape
            raise _bad(agent, space, f"a heading of shape (1,), got shape {shape}", action)
        if a.dtype.kind not in "fiu":
            what = "heading value (theta = pi * value)" if box else "heading (rad)"
            raise _bad(agent, space, f"a real-valued {what}, got dtype {a.dtype}", action)
        x = a.reshape(-1)[0]
    theta = float(x)
    if box:
        if not -1.0 <= theta <= 1.0:  # False for NaN too
            kind = "NaN" if theta != theta else ("infinite" if math.isinf(theta) else "outside [-1, 1]")
            raise _bad(
                agent, space, f"a finite heading value in [-1, 1] (theta = pi * value); this one is {kind}", action
            )
        return heading_of(theta)
    if not HEADING_LOW <= theta <= HEADING_HIGH:  # False for NaN too
        kind = "NaN" if theta != theta else ("infinite" if math.isinf(theta) else "outside [-pi, pi]")
        raise _bad(agent, space, f"a finite heading in [-pi, pi] rad; this one is {kind}", action)
    return theta


def check_scores(agent: str, action: Any, space: spaces.Space[Any], num_gds: int) -> np.ndarray:
    """Router priority scores, shape (K,), finite → float64 (K,). Only their ranking matters (so
    the box view's [−1, 1] scores are used as they are)."""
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
    [−1, 1] of shape (1,), binned by `expert_bin`."""
    if box:
        a = np.asarray(action) if action is not None else None
        if a is None or a.shape not in ((1,), ()):
            shape = None if a is None else a.shape
            raise _bad(agent, space, f"a value of shape (1,), got shape {shape}", action)
        if a.dtype.kind not in "fiu":
            raise _bad(agent, space, f"a real value in [-1, 1], got dtype {a.dtype}", action)
        x = float(a.reshape(-1)[0])
        if not -1.0 <= x <= 1.0:
            raise _bad(agent, space, "a finite value in [-1, 1] mapped to the ratio bins", action)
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


def masked_observation_spaces(
    observation: Mapping[str, spaces.Space[Any]], action: Mapping[str, spaces.Space[Any]]
) -> dict[str, spaces.Space[Any]]:
    """The `action_mask=True` observation spaces (PettingZoo's convention): a Dict with the flat
    `observation` and, for an agent with a Discrete action (the experts' ratio index), an
    `action_mask` int8 (n,) vector — 1 for every index when the agent's action is used, only
    index 0 when it is ignored (so a masked categorical policy has one choice there and learns
    nothing from it)."""
    out: dict[str, spaces.Space[Any]] = {}
    for a, box in observation.items():
        entries: dict[str, spaces.Space[Any]] = {"observation": box}
        act = action[a]
        if isinstance(act, spaces.Discrete):
            entries["action_mask"] = spaces.Box(0, 1, (int(act.n),), dtype=np.int8)
        out[a] = spaces.Dict(entries)
    return out


def with_action_mask(space: spaces.Space[Any], obs: np.ndarray, used: bool) -> dict[str, np.ndarray]:
    """One agent's `action_mask=True` observation (see `masked_observation_spaces`)."""
    out = {"observation": obs}
    if isinstance(space, spaces.Dict) and "action_mask" in space.spaces:
        n = int(space["action_mask"].shape[0])  # type: ignore[index]
        mask = np.ones(n, dtype=np.int8) if used else np.eye(1, n, dtype=np.int8)[0]
        out["action_mask"] = mask
    return out
