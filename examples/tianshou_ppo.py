"""Tianshou: one PPO learner per agent on the AEC box view (`MultiAgentOnPolicyAlgorithm`).

Tianshou's `PettingZooEnv` wants one observation and one action space for all agents: the box
view (`box_actions=True`: every action Box(-1, 1), observations on one range) plus SuperSuit's
`pad_observations_v0` and `pad_action_space_v0` give exactly that, with no clip wrapper.
Tianshou reads the rewards dict after each step: the env's default `reward_at_turn=True` gives the
router and the experts their return in their own step (the env card's Rewards section). Library quirks:
Tianshou's `MultiAgentPolicy` is built with `action_scaling=False, action_bound_method=None`, so
it does not apply its sub-policies' bounds and Gaussian samples leave [-1, 1]: clip them with
`supersuit.clip_actions_v0` (the env never clips silently); Tianshou's `PettingZooEnv` is an
AEC-only wrapper (one agent per step), so the parallel view is not used here.

    python -m examples.tianshou_ppo --steps 20000
"""

from __future__ import annotations

from typing import Any


def make_env(overrides: list[str] | None = None) -> Any:
    import supersuit as ss
    from tianshou.env.pettingzoo_env import PettingZooEnv

    import marl_uav

    aec = marl_uav.env(overrides=overrides, box_actions=True)
    # quirk: Tianshou's MultiAgentPolicy applies no action bounds, hence clip_actions_v0
    return PettingZooEnv(ss.clip_actions_v0(ss.pad_action_space_v0(ss.pad_observations_v0(aec))))


def main(
    steps: int = 20_000, seed: int = 0, overrides: list[str] | None = None, steps_per_collect: int = 256
) -> dict[str, Any]:
    import numpy as np
    import torch
    from tianshou.algorithm import PPO
    from tianshou.algorithm.algorithm_base import policy_within_training_step
    from tianshou.algorithm.modelfree.reinforce import ProbabilisticActorPolicy
    from tianshou.algorithm.multiagent.marl import MultiAgentOnPolicyAlgorithm
    from tianshou.algorithm.optim import AdamOptimizerFactory
    from tianshou.data import Collector, VectorReplayBuffer
    from tianshou.env import DummyVectorEnv
    from tianshou.utils.net.common import Net
    from tianshou.utils.net.continuous import ContinuousActorProbabilistic, ContinuousCritic
    from torch.distributions import Independent, Normal

    np.random.seed(seed)  # noqa: NPY002  (Tianshou's exploration noise draws from the global generator)
    torch.manual_seed(seed)
    env = make_env(overrides)
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]

    def dist(loc_scale: tuple[torch.Tensor, torch.Tensor]) -> Independent:
        loc, scale = loc_scale
        return Independent(Normal(loc, scale), 1)

    algorithms = []
    for _ in env.agents:
        actor = ContinuousActorProbabilistic(
            preprocess_net=Net(state_shape=obs_dim, hidden_sizes=[64]), action_shape=act_dim, max_action=1.0
        )
        critic = ContinuousCritic(preprocess_net=Net(state_shape=obs_dim, hidden_sizes=[64]))
        policy = ProbabilisticActorPolicy(
            actor=actor, dist_fn=dist, action_space=env.action_space, action_scaling=False, action_bound_method=None
        )
        algorithms.append(PPO(policy=policy, critic=critic, optim=AdamOptimizerFactory(lr=3e-4), gamma=0.99))
    marl = MultiAgentOnPolicyAlgorithm(algorithms=algorithms, env=env)
    train_envs = DummyVectorEnv([lambda: make_env(overrides)])
    train_envs.seed(seed)
    buffer = VectorReplayBuffer(steps_per_collect, len(train_envs))
    collector = Collector(marl, train_envs, buffer, exploration_noise=True)
    collected, updates = 0, 0
    while collected < steps:
        stats = collector.collect(n_step=steps_per_collect, reset_before_collect=collected == 0)
        collected += int(stats.n_collected_steps)
        with policy_within_training_step(marl.policy):
            marl.update(buffer, batch_size=64, repeat=1)
        updates += 1
        buffer.reset()
    return {"algorithm": marl, "collected": collected, "updates": updates, "agents": list(env.agents)}


if __name__ == "__main__":
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a file from any directory
    from examples._cli import cli

    def run(a, ov):
        out = main(a.steps, a.seed, ov)
        return f"collected {out['collected']} agent-steps in {out['updates']} updates"

    cli(__doc__, 20_000, run)
