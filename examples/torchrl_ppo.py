"""TorchRL: one PPO learner per group (uav / router / experts) on the AEC env or the parallel env.

`PettingZooWrapper` turns the AEC env into a TorchRL env with one entry per group; with
`use_mask=True` (required for AEC envs) each group's `mask` says which agent acts at a step. The
box view gives every group a Box(-1, 1) action (a TanhNormal policy fits as it is).

Rewards: TorchRL records, at each step, the rewards dict after the acting agent's step. The
env's default `reward_at_turn=True` delivers each agent's return in its own step, so the router's
and experts' own steps carry it; with `reward_at_turn=False` the team reward lands on the uav's
steps and their own steps carry 0 (the env card's Rewards section). This recipe computes the
advantage over the whole time series from every step's reward (so either mode works) and trains
each group on the steps where it acted: the AEC env's `mask`, or, on the parallel env, `is_due`
at observation index 0 (the parallel view rewards only used actions).

    python -m examples.torchrl_ppo --view aec --steps 20000
"""

from __future__ import annotations

from typing import Any


def groups(num_gds: int) -> dict[str, list[str]]:
    return {"uav": ["uav"], "router": ["router"], "experts": [f"expert_{k}" for k in range(num_gds)]}


def make_env(view: str = "aec", overrides: list[str] | None = None, seed: int = 0, reward_at_turn: bool = True) -> Any:
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    import marl_uav

    if view == "aec":
        pz = marl_uav.raw_env(overrides=overrides, box_actions=True, reward_at_turn=reward_at_turn)
    else:
        pz = marl_uav.parallel_env(overrides=overrides, box_actions=True)
    return PettingZooWrapper(pz, use_mask=view == "aec", group_map=groups(pz.scenario.num_gds), seed=seed)


def main(
    steps: int = 20_000,
    seed: int = 0,
    view: str = "aec",
    overrides: list[str] | None = None,
    frames_per_batch: int = 256,
) -> dict[str, Any]:
    import torch
    from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
    from torch import nn
    from torchrl.collectors import Collector
    from torchrl.modules import ProbabilisticActor, TanhNormal
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.value.functional import generalized_advantage_estimate

    torch.manual_seed(seed)
    env = make_env(view, overrides, seed)
    nets, actors, critics, losses = {}, [], {}, {}
    for g in env.group_map:
        n_obs = env.observation_spec[g, "observation"].shape[-1]
        n_act = env.full_action_spec[g, "action"].shape[-1]
        pi = nn.Sequential(nn.Linear(n_obs, 64), nn.Tanh(), nn.Linear(64, 2 * n_act), NormalParamExtractor())
        vf = nn.Sequential(nn.Linear(n_obs, 64), nn.Tanh(), nn.Linear(64, 1))
        nets[g] = (pi, vf)

        def actor(prefix: tuple[str, ...], pi: nn.Module = pi) -> ProbabilisticActor:
            return ProbabilisticActor(
                TensorDictModule(
                    pi, in_keys=[(*prefix, "observation")], out_keys=[(*prefix, "loc"), (*prefix, "scale")]
                ),
                in_keys={"loc": (*prefix, "loc"), "scale": (*prefix, "scale")},
                out_keys=[(*prefix, "action")],
                distribution_class=TanhNormal,
                distribution_kwargs={"low": -1.0, "high": 1.0},
                return_log_prob=True,
                log_prob_key=(*prefix, "action_log_prob"),
            )

        actors.append(actor((g,)))  # nested keys, for collecting
        critics[g] = TensorDictModule(vf, in_keys=[(g, "observation")], out_keys=[(g, "state_value")])
        flat_critic = TensorDictModule(vf, in_keys=["observation"], out_keys=["state_value"])
        losses[g] = ClipPPOLoss(actor(()), flat_critic, entropy_coeff=1e-3, normalize_advantage=True)
        losses[g].set_keys(sample_log_prob="action_log_prob")
    policy = TensorDictSequential(*actors)
    params = [p for pi, vf in nets.values() for p in (*pi.parameters(), *vf.parameters())]
    opt = torch.optim.Adam(params, lr=3e-4)
    collector = Collector(
        env, policy, frames_per_batch=frames_per_batch, total_frames=steps, auto_register_policy_transforms=False
    )
    trained = dict.fromkeys(env.group_map, 0)
    for data in collector:
        done = data["next", "done"].float()  # (T, 1): the whole env's episode end
        for g in env.group_map:
            with torch.no_grad():
                critics[g](data)
                critics[g](data["next"])
            n_agents = len(env.group_map[g])
            rew = data["next", g, "reward"]  # (T, n_agents, 1)
            d = done.unsqueeze(1).expand(-1, n_agents, -1)
            # GAE over time, per agent (time is the leading dimension here, so move it last-but-one)
            adv, target = generalized_advantage_estimate(
                0.99,
                0.95,
                data[g, "state_value"].transpose(0, 1),
                data["next", g, "state_value"].transpose(0, 1),
                rew.transpose(0, 1),
                d.transpose(0, 1).bool(),
                d.transpose(0, 1).bool(),
                time_dim=-2,
            )
            acted = data[g, "mask"] if view == "aec" else data[g, "observation"][..., 0] > 0.5  # is_due, index 0
            flat = data[g].select("observation", "action", "action_log_prob").clone()
            flat.set("advantage", adv.transpose(0, 1))
            flat.set("value_target", target.transpose(0, 1))
            batch = flat[acted]
            if batch.batch_size[0] < 2:
                continue
            out = losses[g](batch)
            loss = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
            opt.zero_grad()
            loss.backward()
            opt.step()
            trained[g] += int(batch.batch_size[0])
    collector.shutdown()
    return {"env": env, "policy": policy, "trained_samples": trained, "frames": steps}


if __name__ == "__main__":
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a file from any directory
    import marl_uav
    from examples._cli import cli, frames_for

    def run(a, ov):
        # a TorchRL frame is one env step: one agent's turn (AEC), every agent's action (parallel)
        per_frame = 1 if a.view == "aec" else len(marl_uav.raw_env(overrides=ov).possible_agents)
        out = main(frames_for(a.steps, per_frame), a.seed, a.view, ov)
        return f"{a.view}: samples trained per group {out['trained_samples']}"

    cli(__doc__, 20_000, run, lambda p: p.add_argument("--view", choices=["aec", "parallel"], default="aec"))
