# The main comparison (paper Table IV and the d_max = 0.8 km point of Fig. 3):
# K = 4 GDs, U = 2, d_max = 800 m; every method, three training seeds, 200 test episodes, with the
# paper's update path (configs/train/paper_update.yaml).
#   marl-uav sweep --config configs/experiments/default_table.yaml --workers 2
name: default_table
description: "K=4, U=2, d_max=0.8 km: accuracy, headroom, per-GD offloading success (Table IV), all methods"
base: ../train/paper_update.yaml   # the paper's update path (docs/results/learning.md has ours)
methods: [hdrl_moe, hdrl, hdrl_ue, ft, gi, decentralised]
seeds: [0, 1, 2]
overrides:
  - scenario.gds.count=4
  - scenario.offload.max_offload=2
  - scenario.reward.d_max_m=800
  - eval.episodes=200
grid: []
