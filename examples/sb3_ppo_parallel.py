"""SB3 PPO with one shared policy for all agents, through SuperSuit, on the parallel box view.

The box view (`box_actions=True`) gives every agent a Box(-1, 1) action and one observation
range, so SuperSuit's padding and agent indicator need no clip or normalise wrapper. Library
quirk: SuperSuit's SB3 vec env has no `seed()` (its `reset(seed=)` and `PPO(seed=)` call it and
fail), so seed torch with `set_random_seed` and the envs through the inner vec env,
`venv.venv.reset(seed=...)`; SB3's own unseeded resets then continue the env's seed sequence.

    python -m examples.sb3_ppo_parallel --steps 50000
"""

from __future__ import annotations

from typing import Any


def make_vec_env(n_envs: int = 2, overrides: list[str] | None = None) -> Any:
    import supersuit as ss

    import marl_uav

    pe = marl_uav.parallel_env(overrides=overrides, box_actions=True)
    pe = ss.agent_indicator_v0(ss.pad_action_space_v0(ss.pad_observations_v0(pe)))
    vec = ss.pettingzoo_env_to_vec_env_v1(pe)
    return ss.concat_vec_envs_v1(vec, n_envs, num_cpus=0, base_class="stable_baselines3")


def main(steps: int = 50_000, seed: int = 0, overrides: list[str] | None = None) -> dict[str, Any]:
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import set_random_seed

    set_random_seed(seed)  # quirk: no PPO(seed=...), the SuperSuit vec env has no seed()
    venv = make_vec_env(overrides=overrides)
    venv.venv.reset(seed=seed)  # quirk: seed the envs through the inner vec env
    model = PPO("MlpPolicy", venv, n_steps=128, batch_size=128, n_epochs=2, verbose=0)
    model.learn(total_timesteps=steps)
    obs, _ = venv.venv.reset(seed=seed + 1)
    action, _ = model.predict(obs, deterministic=True)
    return {"model": model, "timesteps": model.num_timesteps, "action": action, "venv": venv}


if __name__ == "__main__":
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a file from any directory
    from examples._cli import cli

    cli(__doc__, 50_000, lambda a, ov: f"trained {main(a.steps, a.seed, ov)['timesteps']} agent-steps")
