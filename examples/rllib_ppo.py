"""RLlib PPO on the AEC env: three policies (uav, router, one expert policy shared by the experts).

RLlib's `PettingZooEnv` wrapper reads `last()` at an agent's next turn and credits it to the
agent's previous action, so the recipe builds the AEC env with `reward_at_turn=False`: `last()`
then shows the return earned since the agent's own last turn, which is the return of that
previous action (on time; the default `reward_at_turn=True` would hand RLlib each decision's
return one decision late). RLlib samples one router step per period. Mixed spaces (Box headings
and scores, Discrete expert ratios) are fine for RLlib; no box view needed. `view="parallel"`
uses RLlib's `ParallelPettingZooEnv` on the parallel env with `due_only=True`: only the agents
whose action counts are asked, so RLlib samples the router once per period and U experts per
decision there (not every slot, not K), each returned agent's reward the return since it was
last asked.

    python -m examples.rllib_ppo --steps 40000   (agent-steps: ceil(steps / 2000) iterations)
"""

from __future__ import annotations

from typing import Any


def policy_of(agent_id: str, *args: Any, **kwargs: Any) -> str:
    return "expert" if agent_id.startswith("expert_") else agent_id


def make_env(view: str = "aec", overrides: list[str] | None = None) -> Any:
    """The env as RLlib sees it: `PettingZooEnv` over the AEC env (`reward_at_turn=False`, see the
    module docstring) or `ParallelPettingZooEnv` over the `due_only` parallel env."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv, PettingZooEnv

    import marl_uav

    if view == "aec":
        return PettingZooEnv(marl_uav.env(overrides=overrides, reward_at_turn=False))
    if view == "parallel":
        return ParallelPettingZooEnv(marl_uav.parallel_env(overrides=overrides, due_only=True))
    raise ValueError(f"view: expected 'aec' or 'parallel', got {view!r}")


def main(
    iterations: int = 20, seed: int = 0, overrides: list[str] | None = None, batch: int = 2000, view: str = "aec"
) -> dict[str, Any]:
    import ray
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.tune.registry import register_env

    make_env(view, overrides)  # a bad view fails here, in one line, before Ray starts
    register_env("marl_uav", lambda cfg: make_env(view, cfg.get("overrides")))
    ray.init(num_cpus=1, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)
    try:
        config = (
            PPOConfig()
            .environment("marl_uav", env_config={"overrides": overrides})
            .multi_agent(policies={"uav", "router", "expert"}, policy_mapping_fn=policy_of)
            .env_runners(num_env_runners=0, rollout_fragment_length="auto")
            .training(train_batch_size_per_learner=batch, minibatch_size=min(128, batch), num_epochs=1)
            .debugging(seed=seed)
        )
        algo = config.build_algo()
        results = [algo.train() for _ in range(iterations)]
        algo.stop()
    finally:
        ray.shutdown()
    return {"results": results, "iterations": iterations}


if __name__ == "__main__":
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a file from any directory
    from examples._cli import cli, frames_for

    def run(a, ov):
        # RLlib trains in iterations of a 2000-step batch (AEC: one step is one agent's turn)
        out = main(frames_for(a.steps, 2000), a.seed, ov, view=a.view)
        return "\n".join(f"{i} {r['env_runners'].get('episode_return_mean')}" for i, r in enumerate(out["results"]))

    cli(__doc__, 40_000, run, lambda p: p.add_argument("--view", choices=["aec", "parallel"], default="aec"))
