# Paper Fig. 4 (§V-D) on the trade-off scenario: non-IID data (each GD's stream sorted by
# local entropy, GD 1 hardest), d_max = 0.8 km, fixed λ: flights, per-GD offload shares and
# accuracy of every method, three seeds, the default update path.
#   marl-uav sweep --config configs/experiments/tradeoff_noniid.yaml --workers 2
name: tradeoff_noniid
description: "Fig. 4, trade-off scenario, K=6, U=2: non-IID streams"
base: ../tradeoff.yaml
methods: [hdrl_moe, hdrl, hdrl_ue, ft, gi, decentralised]
seeds: [0, 1, 2]
overrides:
  - scenario.reward.d_max_m=800
  - scenario.data.stream=non_iid
  - eval.episodes=200
grid: []
