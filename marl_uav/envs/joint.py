"""The joint view of CoInference: a Gymnasium env with one centralised controller.

For SB3/CleanRL-style single-agent baselines against HDRL-MoE. One `step` per slot.

* Observation: the global state (`state()` of the AEC env: uav observation ⊕ rates / r_max ⊕
  delivered bits / D), a float32 Box whose entries share one range (the box view's
  `common_range`, from the config).
* Action: one float32 Box(−1, 1) of 1 + 2K entries, all decisions at once:
  `[a, s_1..s_K, x_1..x_K]` — the heading θ = π·a (rad, used every slot); router priority
  scores s (top-U, ties to the lower index) and expert values x (ratio index by |Ω| equal bins
  of [−1, 1], `expert_bin`), used only at a decision slot (for the selected GDs) and ignored
  otherwise — but always checked against the Box, so a policy's output stays valid. Passes
  Gymnasium's and SB3's env checkers with no warning.
* Reward: the team reward r[n]; `terminated` after slot N; `truncated` after `max_cycles` slots
  when that is shorter.
* Info: the AEC env's info keys (without `slots_since_last_turn`), plus `is_decision` (bool:
  whether the *next* step's scores and expert values will be used).

Registered as `marl_uav/CoInferenceJoint-v0` (`gymnasium.make` after `import marl_uav`; the
spec's `max_episode_steps` is None: the env ends its own episodes). The constructor is the AEC
env's (`EpisodeViews`) without its switches (the action is one Box anyway; the one agent gets the
team reward every step).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from marl_uav.envs import JOINT_ID
from marl_uav.envs.episode import RENDER_MODES, EpisodeViews, check_options
from marl_uav.envs.spaces import F32, EnvSpaces, expert_bin, heading_of


class CoInferenceJointEnv(EpisodeViews, gymnasium.Env[np.ndarray, np.ndarray]):  # type: ignore[misc, unused-ignore]  # render(mode)
    """The joint env; see the module docstring."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 4}

    VIEW = "joint"
    OPTIONS: frozenset[str] = frozenset()

    def _build(self) -> None:
        sp = EnvSpaces.build(self._ep.world, self._ep.layout, box_actions=True)
        k = self._ep.num_gds
        self._k = k
        self._num_ratios = sp.num_ratios
        self.observation_space = sp.state
        self.action_space = spaces.Box(-np.ones(1 + 2 * k, dtype=F32), np.ones(1 + 2 * k, dtype=F32), dtype=F32)
        self._space_text = f"Box(-1, 1, ({1 + 2 * k},), float32)"
        # the registered spec, as gymnasium.make would set it (so check_env finds one either way)
        self.spec = dataclasses.replace(gymnasium.spec(JOINT_ID), kwargs=dict(self._kwargs))

    def _info(self) -> dict[str, Any]:
        return {**self._ep.info, "is_decision": self._ep.is_decision()}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        check_options(options)
        self._ep.reset(seed)  # checks the seed (the envs' and the sim's rule) before anything else
        super().reset(seed=None if seed is None else int(seed))
        if seed is not None:
            self.action_space.seed(int(seed))
        if self._renderer is not None:
            self._renderer.reset()
        return self._ep.state(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        ep = self._ep
        if ep.st is None:
            raise ValueError("step: call reset() before step()")
        if any(self._ended()):
            raise ValueError("step: the mission is over; call reset()")
        a = np.asarray(action) if action is not None else None
        k = self._k
        if a is None or a.shape != (1 + 2 * k,) or a.dtype.kind not in "fiu":
            shape = None if a is None else a.shape
            dtype = "" if a is None else f", dtype {a.dtype}"
            raise ValueError(
                f"joint action: expected a real-valued action in {self._space_text} ([heading, {k} router scores, "
                f"{k} expert values]), got shape {shape}{dtype}: {action!r}"
            )
        a = a.astype(np.float64, copy=False)
        bad = ~((a >= -1.0) & (a <= 1.0))  # True for NaN too
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            part = "heading" if i == 0 else (f"router score {i - 1}" if i <= k else f"expert value {i - 1 - k}")
            raise ValueError(
                f"joint action: expected an action in {self._space_text}; entry {i} ({part}) = {float(a[i])!r} is NaN, "
                "infinite or outside [-1, 1]"
            )
        if ep.is_decision():
            selected = ep.select(a[1 : 1 + k])
            w = self._num_ratios
            idx = np.array([expert_bin(float(x), w) for x in a[1 + k :]], dtype=np.int64)
            ep.decide(selected, np.where(selected, idx, 0))
        res = ep.advance(heading_of(float(a[0])))
        terminated, truncated = self._ended()
        return ep.state(), float(res.reward_B[0]), terminated, truncated, self._info()
