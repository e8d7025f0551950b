"""TorchRL: IPPO (one PPO learner per group, each agent on its own observation) on the batched
TorchRL env `marl_uav.torchrl_env()` — B episodes in lockstep, no PettingZoo in between.

The pattern of TorchRL's multi-agent PPO example (`examples/multiagent/mappo_ippo.py`), per group:
`uav` and `router` get a TanhNormal policy on their Bounded action (heading in [−π, π], scores in
[0, 1]); `experts` a Categorical policy over Ω. Each agent is rewarded at the steps that used its
action with the return since its previous one (the env's default `reward_at_turn=True`); the
advantage runs over the whole time series, and each group is trained only on the steps where its
action was used: the group's `mask` (the router at decision slots), for the
experts `mask ∧ next.selected` (due and selected by the router in that step).

    python -m examples.torchrl_batched_ippo --steps 20000
"""

from __future__ import annotations

from typing import Any


def main(
    steps: int = 20_000,
    seed: int = 0,
    overrides: list[str] | None = None,
    num_envs: int = 8,
    frames_per_batch: int | None = None,
) -> dict[str, Any]:
    import torch
    from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
    from torch import nn
    from torchrl.collectors import Collector
    from torchrl.modules import ProbabilisticActor, TanhNormal
    from torchrl.objectives import ClipPPOLoss
    from torchrl.objectives.value.functional import generalized_advantage_estimate

    import marl_uav

    torch.manual_seed(seed)
    env = marl_uav.torchrl_env(overrides=overrides, num_envs=num_envs, seed=seed)
    n_slots = env.world.num_slots
    frames = frames_per_batch or num_envs * n_slots  # one episode of every env per batch
    nets: dict[str, tuple[nn.Module, nn.Module]] = {}
    actors, critics, losses = [], {}, {}
    for g in env.group_map:
        n_obs = env.observation_spec[g, "observation"].shape[-1]
        spec = env.full_action_spec[g, "action"]
        discrete = g == "experts"
        n_out = env.num_ratios if discrete else 2 * spec.shape[-1]
        head: list[nn.Module] = [] if discrete else [NormalParamExtractor()]
        pi = nn.Sequential(nn.Linear(n_obs, 64), nn.Tanh(), nn.Linear(64, n_out), *head)
        vf = nn.Sequential(nn.Linear(n_obs, 64), nn.Tanh(), nn.Linear(64, 1))
        nets[g] = (pi, vf)

        def actor(prefix: tuple[str, ...], pi: nn.Module = pi, discrete: bool = discrete, spec: Any = spec) -> Any:
            if discrete:
                module = TensorDictModule(pi, in_keys=[(*prefix, "observation")], out_keys=[(*prefix, "logits")])
                return ProbabilisticActor(
                    module,
                    in_keys={"logits": (*prefix, "logits")},
                    out_keys=[(*prefix, "action")],
                    distribution_class=torch.distributions.Categorical,
                    return_log_prob=True,
                    log_prob_key=(*prefix, "action_log_prob"),
                )
            module = TensorDictModule(
                pi, in_keys=[(*prefix, "observation")], out_keys=[(*prefix, "loc"), (*prefix, "scale")]
            )
            low, high = spec.space.low.flatten()[0].item(), spec.space.high.flatten()[0].item()
            return ProbabilisticActor(
                module,
                in_keys={"loc": (*prefix, "loc"), "scale": (*prefix, "scale")},
                out_keys=[(*prefix, "action")],
                distribution_class=TanhNormal,
                distribution_kwargs={"low": low, "high": high},
                return_log_prob=True,
                log_prob_key=(*prefix, "action_log_prob"),
            )

        actors.append(actor((g,)))
        critics[g] = TensorDictModule(vf, in_keys=[(g, "observation")], out_keys=[(g, "state_value")])
        flat_critic = TensorDictModule(vf, in_keys=["observation"], out_keys=["state_value"])
        losses[g] = ClipPPOLoss(actor(()), flat_critic, entropy_coeff=1e-3, normalize_advantage=True)
        losses[g].set_keys(sample_log_prob="action_log_prob")
    policy = TensorDictSequential(*actors)
    params = [p for pi, vf in nets.values() for p in (*pi.parameters(), *vf.parameters())]
    opt = torch.optim.Adam(params, lr=3e-4)
    collector = Collector(
        env, policy, frames_per_batch=frames, total_frames=steps, auto_register_policy_transforms=False
    )
    trained = dict.fromkeys(env.group_map, 0)
    returns: list[float] = []
    for data in collector:  # (B, T): the env's batch first, then time
        done = data["next", "done"]  # (B, T, 1)
        returns.append(float(data["next", "uav", "reward"].sum() / max(1, int(done.sum()))))
        for g in env.group_map:
            with torch.no_grad():
                critics[g](data)
                critics[g](data["next"])
            n_agents = len(env.group_map[g])
            d = done.unsqueeze(-2).expand(-1, -1, n_agents, -1)  # (B, T, n, 1)
            adv, target = generalized_advantage_estimate(
                0.99,
                0.95,
                data[g, "state_value"].transpose(1, 2),  # (B, n, T, 1): time last but one
                data["next", g, "state_value"].transpose(1, 2),
                data["next", g, "reward"].transpose(1, 2),
                d.transpose(1, 2),
                d.transpose(1, 2),
                time_dim=-2,
            )
            used = data[g, "mask"]
            if g == "experts":
                used = used & data["next", g, "selected"]
            flat = data[g].select("observation", "action", "action_log_prob").clone()
            flat.set("advantage", adv.transpose(1, 2))
            flat.set("value_target", target.transpose(1, 2))
            batch = flat[used]
            if batch.batch_size[0] < 2:
                continue
            out = losses[g](batch)
            loss = out["loss_objective"] + out["loss_critic"] + out["loss_entropy"]
            opt.zero_grad()
            loss.backward()
            opt.step()
            trained[g] += int(batch.batch_size[0])
    collector.shutdown()
    return {"env": env, "policy": policy, "trained_samples": trained, "frames": steps, "episode_returns": returns}


if __name__ == "__main__":
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a file from any directory
    import marl_uav
    from examples._cli import cli, frames_for

    def run(a: Any, ov: list[str] | None) -> str:
        # a TorchRL frame is one slot of one of the B episodes: every agent's action
        out = main(frames_for(a.steps, len(marl_uav.raw_env(overrides=ov).possible_agents)), a.seed, ov)
        returns = ", ".join(f"{r:.2f}" for r in out["episode_returns"])
        return f"samples trained per group {out['trained_samples']}; mean episode return per batch: {returns}"

    cli(__doc__, 20_000, run)
