# The structured_channel recipe (configs/train/structured_channel.yaml) with a planned flight
# (ours, issue 21 item 4; docs/results/flight_plans.md): the UAV flies one plain flight a
# episode — the duty, a probe per GD or a hover over a 5 × 5 lattice — chosen in training by
# successive halving, each round's plans scored by the current team flying them on 300 common
# training episodes; the outlook columns and the expert mask follow the declared plan. On the
# trade-off scenario (test split, 2,000 episodes, 3 seeds) it scored 83.13 ± 0.14 % (GI 81.69,
# the structured_channel recipe 82.47), flight value +0.65; e.g.
#   marl-uav train --config configs/tradeoff.yaml --set ... (see the results file for the command)
# The settings were chosen on the validation split (grid 5 over 11, 300 scoring episodes over 100,
# half the episodes exploring over 0.3).
scenario:
  observation:
    extra_features: true
    outlook: true
    outlook_of: plan
train:
  team:
    heading: planned
  nets:
    critic_arch: factorised
    actor_arch: equivariant
    expert_mask: outlook
  plan:
    plan_grid: 5
    plan_explore: 0.5
    plan_eval_episodes: 300
