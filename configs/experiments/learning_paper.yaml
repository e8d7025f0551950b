# The paper-exact update path (configs/train/paper_update.yaml) on the same runs as
# learning.yaml, so docs/results/learning.md can put the two side by side. Bit-identical to the
# trainer before the learning switches existed, so docs/results/default_table.md already holds
# these runs for every method.
#   marl-uav sweep --config configs/experiments/learning_paper.yaml --workers 2
name: learning_paper
description: "K=4, U=2, d_max=0.8 km: HDRL-MoE, FT, GI with the paper-exact update path"
base: ../train/paper_update.yaml
methods: [hdrl_moe, ft, gi]
seeds: [0, 1, 2]
overrides:
  - scenario.gds.count=4
  - scenario.offload.max_offload=2
  - scenario.reward.d_max_m=800
  - eval.episodes=200
grid: []
