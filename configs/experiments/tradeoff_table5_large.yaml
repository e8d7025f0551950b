# Table V's large-K rows (ours) on the trade-off scenario: HDRL-MoE at K = 32, 64
# (U = K/2), d_max = 0.8 km, fixed λ, three seeds. C(K, U) is astronomically large here: the
# gating step scores one-swap neighbours of the current top-U (train.gating_candidates).
#   marl-uav sweep --config configs/experiments/tradeoff_table5_large.yaml --workers 2
name: tradeoff_table5_large
description: "Table V, trade-off scenario: HDRL-MoE at K = 32, 64 (U = K/2)"
base: ../tradeoff.yaml
methods: [hdrl_moe]
seeds: [0, 1, 2]
overrides:
  - scenario.reward.d_max_m=800
  - eval.episodes=200
grid: []
variants:
  - {scenario.gds.count: 32, scenario.offload.max_offload: 16}
  - {scenario.gds.count: 64, scenario.offload.max_offload: 32}
