# HDRL-MoE that learns (docs/results/learning.md): the default update path (the paper's with its
# defects fixed, plus the critic-guided gating step, the reward baseline, period targets, the
# fingerprint and the residual UAV actor) on the paper's scenario, three training seeds, 200
# test episodes. The paper-exact update path is learning_paper.yaml (the same runs with
# configs/train/paper_update.yaml as the base).
#   marl-uav sweep --config configs/experiments/learning.yaml --workers 2
name: learning
description: "K=4, U=2, d_max=0.8 km: HDRL-MoE, FT, GI with the default (fixed + ours) update path"
base: null
methods: [hdrl_moe, ft, gi]
seeds: [0, 1, 2]
overrides:
  - scenario.gds.count=4
  - scenario.offload.max_offload=2
  - scenario.reward.d_max_m=800
  - eval.episodes=200
grid: []
