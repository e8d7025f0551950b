"""SB3 PPO trains the router alone — `marl_uav.single_agent_env("router", others)`, the heading and
the experts act by `others` (GI's parts by default, or a run directory's team) — and the learned
router is then evaluated as a part of a `ComposedTeam` on the project's fixed test episodes,
beside the team it joined (the same `evaluate_team` that `marl-uav evaluate` uses).

One env step is one sync period (the router decides once per period), so `--steps` counts router
decisions (12 per episode in the paper's scenario). `--num-envs B` (B > 1) trains on B episodes
in lockstep through the native SB3 `VecEnv` over the batched sim
(`marl_uav.single_agent_vec_env`), with `n_steps` per env scaled so a rollout holds as many
decisions; `PPO(seed=…)` seeds it the SB3 way.

    python -m examples.sb3_router --steps 20000
    python -m examples.sb3_router --steps 20000 --num-envs 16
    python -m examples.sb3_router --steps 20000 --others runs/run-…/hdrl_moe
"""

from __future__ import annotations

from typing import Any

import numpy as np


class SB3Router:
    """An SB3 policy as the team's router part: scores from the observation o[n] of every episode."""

    def __init__(self, model: Any) -> None:
        self.model = model

    def scores(self, world: Any, st: Any, *, explore: bool) -> np.ndarray:
        from marl_uav.sim import observation

        action, _ = self.model.predict(observation(world, st), deterministic=not explore)
        return np.asarray(action, dtype=np.float64)


def main(
    steps: int = 20_000,
    seed: int = 0,
    overrides: list[str] | None = None,
    others: str | None = None,
    eval_episodes: int = 200,
    eval_split: str = "test",
    num_envs: int = 1,
) -> dict[str, Any]:
    import dataclasses

    import torch
    from stable_baselines3 import PPO

    import marl_uav
    from agents.base import ComposedTeam
    from marl_uav.evaluation.config import EvalConfig
    from marl_uav.evaluation.metrics import evaluate_team, evaluation_world

    torch.set_num_threads(1)
    if num_envs == 1:
        env = marl_uav.single_agent_env("router", others, overrides=overrides)
        scenario = env.ep.scenario
    else:
        env = marl_uav.single_agent_vec_env("router", others, num_envs=num_envs, overrides=overrides)
        scenario = env.world.cfg
    n_steps = max(1, 240 // num_envs)  # a rollout of about 240 decisions either way
    model = PPO("MlpPolicy", env, n_steps=n_steps, batch_size=60, seed=seed, verbose=0)
    model.learn(total_timesteps=steps)
    world = evaluation_world(scenario, EvalConfig(episodes=eval_episodes, split=eval_split))
    base = env.others
    learned = dataclasses.replace(base, router=SB3Router(model))
    assert isinstance(learned, ComposedTeam)
    res = {
        name: evaluate_team(world, team, episodes=eval_episodes)
        for name, team in (("sb3_router", learned), ("others", base))
    }
    acc = {name: float(r.metrics["accuracy"]) for name, r in res.items()}
    return {"model": model, "timesteps": model.num_timesteps, "accuracy": acc, "split": eval_split}


if __name__ == "__main__":
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a file from any directory
    from examples._cli import cli

    def run(a: Any, ov: list[str] | None) -> str:
        out = main(a.steps, a.seed, ov, a.others, num_envs=a.num_envs)
        acc = out["accuracy"]
        return (
            f"{out['timesteps']} router steps; {out['split']} accuracy: SB3 router {100 * acc['sb3_router']:.2f} %, "
            f"the others' own router {100 * acc['others']:.2f} %"
        )

    def flags(p: Any) -> None:
        p.add_argument("--others", default=None, help="a run directory (default: GI's parts)")
        p.add_argument("--num-envs", type=int, default=1, help="B > 1: the native SB3 VecEnv over B episodes")

    cli(__doc__, 20_000, run, flags)
