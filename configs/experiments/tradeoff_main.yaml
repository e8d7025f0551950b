# The trade-off scenario's main comparison (configs/tradeoff.yaml: K = 6, U = 2, α = 5 beyond
# 100 m, D = 60 Mbit, Ω = {0, 0.01, 0.02, 0.04}; bounds in docs/results/tradeoff.md) at the
# default d_max = 0.8 km with the fixed λ: every method, three training seeds, 200 test episodes.
#   marl-uav sweep --config configs/experiments/tradeoff_main.yaml --workers 2
name: tradeoff_main
description: "trade-off scenario (K=6, U=2, d_max=0.8 km): every method, default update path"
base: ../tradeoff.yaml
methods: [hdrl_moe, gi, ft, hdrl, hdrl_ue, decentralised]
seeds: [0, 1, 2]
overrides:
  - eval.episodes=200
grid: []
