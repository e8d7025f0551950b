# Fig. 3 / Table IV on the trade-off scenario (configs/tradeoff.yaml: K = 6, U = 2): accuracy vs
# d_max with the Lagrangian constraint. d_max binds below ≈ 250 m here (docs/results/tradeoff.md);
# 400–1000 m is the paper's range.
#   marl-uav sweep --config configs/experiments/tradeoff_fig3.yaml --workers 2
name: tradeoff_fig3
description: "Fig. 3 / Table IV, trade-off scenario: accuracy vs d_max (Lagrangian), K=6, U=2"
base: ../tradeoff.yaml
methods: [hdrl_moe, hdrl, hdrl_ue, ft, gi, decentralised]
seeds: [0, 1, 2]
overrides:
  - train.constraint=lagrangian
  - eval.episodes=200
grid:
  - key: scenario.reward.d_max_m
    values: [800, 600, 1000, 400, 200, 100]
