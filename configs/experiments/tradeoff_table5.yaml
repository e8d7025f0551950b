# Paper Table V and Fig. 5 on the trade-off scenario: accuracy vs the number of GDs
# K ∈ {2, 4, 8, 16} with U = K/2, HDRL-MoE vs HDRL (monolithic inference actor), d_max = 0.8 km,
# fixed λ, three seeds. Fig. 5 (episodes to 95 % of the final reward) reads the K = 8 and 16
# runs' log.csv. K = 32, 64 for HDRL-MoE: tradeoff_table5_large.yaml.
#   marl-uav sweep --config configs/experiments/tradeoff_table5.yaml --workers 2
name: tradeoff_table5
description: "Table V / Fig. 5, trade-off scenario: accuracy vs K (U = K/2)"
base: ../tradeoff.yaml
methods: [hdrl_moe, hdrl]
seeds: [0, 1, 2]
overrides:
  - scenario.reward.d_max_m=800
  - eval.episodes=200
grid: []
variants:
  - {scenario.gds.count: 2, scenario.offload.max_offload: 1}
  - {scenario.gds.count: 4, scenario.offload.max_offload: 2}
  - {scenario.gds.count: 8, scenario.offload.max_offload: 4}
  - {scenario.gds.count: 16, scenario.offload.max_offload: 8}
