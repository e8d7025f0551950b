"""SB3 TD3 and SAC on the joint view: one centralised controller (a Gymnasium env).

`gymnasium.make("marl_uav/CoInferenceJoint-v0")` after `import marl_uav`; the action is one
Box(-1, 1) (heading, router scores, expert values), so SB3 needs no wrapper.

    python -m examples.sb3_joint --algo sac --steps 20000
"""

from __future__ import annotations

from typing import Any


def main(steps: int = 20_000, seed: int = 0, algo: str = "sac", overrides: list[str] | None = None) -> dict[str, Any]:
    import gymnasium
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    import marl_uav  # noqa: F401  (registers the ids)

    cls = {"sac": SAC, "td3": TD3}[algo]
    env = Monitor(gymnasium.make("marl_uav/CoInferenceJoint-v0", overrides=overrides))
    model = cls("MlpPolicy", env, learning_starts=min(100, steps // 2), seed=seed, verbose=0)
    model.learn(total_timesteps=steps)
    ret, _ = evaluate_policy(model, env, n_eval_episodes=2)
    return {"model": model, "timesteps": model.num_timesteps, "mean_return": float(ret)}


if __name__ == "__main__":
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a file from any directory
    from examples._cli import cli

    def run(a, ov):
        out = main(a.steps, a.seed, a.algo, ov)
        return f"{a.algo}: {out['timesteps']} steps, mean return over 2 episodes {out['mean_return']:.4f}"

    cli(__doc__, 20_000, run, lambda p: p.add_argument("--algo", choices=["sac", "td3"], default="sac"))
