# A cheap check of Fig. 3's premise in our geometry: does tightening d_max from 0.8 to 0.4 km
# change anything? HDRL-MoE and GI, Lagrangian λ (each point trained against its own d_max),
# three seeds. The full figure (default update path, six methods, 0.1–1.0 km) is paper_fig3.yaml.
#   marl-uav sweep --config configs/experiments/dmax_check.yaml --workers 2
name: dmax_check
description: "d_max 400 vs 800 m, Lagrangian constraint, HDRL-MoE and GI, K=4, U=2"
base: ../train/paper_update.yaml   # the paper's update path, as its committed results (docs/results/dmax_check.md)
methods: [hdrl_moe, gi]
seeds: [0, 1, 2]
overrides:
  - train.constraint=lagrangian
  - scenario.gds.count=4
  - scenario.offload.max_offload=2
  - eval.episodes=200
grid:
  - key: scenario.reward.d_max_m
    values: [400, 800]
