"""Fuzz of issue 23's shadowing fix: with `channel.shadowing_db = 4` every view's observations
and state stay inside their declared spaces, and every reward is finite.

    python -m tests.fuzz_shadowing [EPISODES] [MODEL,…]   (default 1000 per view, free_space)

Views: AEC, AEC box, parallel, parallel box, joint, the batched TorchRL env (8 episodes a batch,
its observation specs) and the single-agent env of each group (issue 36: every view); channel
models: any of free_space, log_distance, al_hourani. Each alternates
`observation.extra_features` off / on by episode and draws random actions from its spaces (the
UAV's heading uniform). Prints one line per model and view (episodes, checks, violations) and
exits 1 on any violation.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

BASE = ["data.table=synthetic", "data.synthetic_samples=400", "channel.shadowing_db=4"]


VIEWS = (
    "aec",
    "aec_box",
    "parallel",
    "parallel_box",
    "joint",
    "torchrl",
    "single_router",
    "single_experts",
    "single_uav",
)
MODELS = ("free_space", "log_distance", "al_hourani")


def _envs(view: str, model: str = "free_space") -> list[Any]:
    import marl_uav

    out: list[Any] = []
    for extra in ("false", "true"):
        ov = [*BASE, f"observation.extra_features={extra}", f"channel.model={model}"]
        if view == "torchrl":
            out.append(marl_uav.torchrl_env(overrides=ov, num_envs=8, seed=len(out)))
        elif view.startswith("single_"):
            out.append(marl_uav.single_agent_env(view.removeprefix("single_"), overrides=ov))
        elif view.startswith("aec"):
            out.append(marl_uav.raw_env(overrides=ov, box_actions=view.endswith("box")))
        elif view.startswith("parallel"):
            out.append(marl_uav.parallel_env(overrides=ov, box_actions=view.endswith("box")))
        else:
            out.append(marl_uav.joint_env(overrides=ov))
    return out


def _aec_episode(env: Any, seed: int) -> tuple[int, int]:
    env.reset(seed=seed)
    checks = bad = 0
    for a in env.agent_iter():
        obs, r, term, trunc, _ = env.last()
        checks += 3
        bad += not env.observation_space(a).contains(obs)
        bad += not env.state_space.contains(env.state())
        bad += not np.isfinite(r)
        env.step(None if term or trunc else env.action_space(a).sample())
    return checks, bad


def _par_episode(env: Any, seed: int) -> tuple[int, int]:
    obs, _ = env.reset(seed=seed)
    checks = bad = 0
    while env.agents:
        checks += 1 + len(obs)
        bad += not env.state_space.contains(env.state())
        bad += sum(not env.observation_space(a).contains(o) for a, o in obs.items())
        obs, rew, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
        checks += len(rew)
        bad += sum(not np.isfinite(v) for v in rew.values())
    return checks, bad


def _joint_episode(env: Any, seed: int) -> tuple[int, int]:
    obs, _ = env.reset(seed=seed)
    checks = bad = 0
    done = False
    while not done:
        checks += 2
        bad += not env.observation_space.contains(obs)
        obs, r, term, trunc, _ = env.step(env.action_space.sample())
        bad += not np.isfinite(r)
        done = term or trunc
    return checks, bad


def _torchrl_episode(env: Any, seed: int) -> tuple[int, int]:
    import torch

    td = env.reset()
    checks = bad = 0
    while True:
        for g in ("uav", "router", "experts"):
            checks += 1
            bad += not bool(env.observation_spec[g]["observation"].is_in(td[g, "observation"]))
        td = env.step(env.rand_action(td))["next"]
        checks += 1
        bad += not bool(torch.isfinite(td["uav", "reward"]).all())
        if bool(td["done"].all()):
            return checks, bad


def fuzz(view: str, episodes: int, model: str = "free_space") -> tuple[int, int]:
    envs = _envs(view, model)
    run = {"aec": _aec_episode, "par": _par_episode, "joi": _joint_episode, "tor": _torchrl_episode}.get(
        view[:3], _joint_episode
    )
    for i, env in enumerate(envs):
        if view == "torchrl":
            continue  # seeded at construction; rand_action draws from the specs' torch generator
        env.reset(seed=i)
        gym_like = view == "joint" or view.startswith("single_")
        spaces = [env.action_space] if gym_like else [env.action_space(a) for a in env.possible_agents]
        for j, sp in enumerate(spaces):
            sp.seed(1000 + 100 * i + j)
    checks = bad = 0
    for e in range(episodes):
        c, b = run(envs[e % 2], e)
        checks += c
        bad += b
    return checks, bad


def main() -> int:
    episodes = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
    models = sys.argv[2].split(",") if len(sys.argv) > 2 else ["free_space"]
    worst = 0
    for model in models:
        for view in VIEWS:
            checks, bad = fuzz(view, episodes, model)
            print(f"{model:12s} {view:14s} episodes {episodes}  checks {checks}  violations {bad}", flush=True)
            worst += bad
    return 1 if worst else 0


if __name__ == "__main__":
    raise SystemExit(main())
