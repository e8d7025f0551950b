# Paper Fig. 3 (and Table IV at d_max = 0.8 km) on the paper's scenario: accuracy vs the
# path-deviation requirement d_max, all six methods trained with the Lagrangian constraint
# (λ by dual ascent on d_dev − d_max, so each d_max trains its own policy), three seeds, the
# default update path. d_max = 100 / 200 m is where the requirement binds in this geometry (a
# flight that serves any GD costs ≤ ~370 m, docs/evaluation.md); 400–1000 m is the paper's range.
# 800 m runs first (Table IV, the paper's headline point). FT flies the reference path with
# the follower's ~15 m lag, so λ and d_max still touch its critic: it is trained at every d_max.
#   marl-uav sweep --config configs/experiments/paper_fig3.yaml --workers 2
name: paper_fig3
description: "Fig. 3 / Table IV, paper's scenario: accuracy vs d_max (Lagrangian), K=4, U=2"
base: null
methods: [hdrl_moe, hdrl, hdrl_ue, ft, gi, decentralised]
seeds: [0, 1, 2]
overrides:
  - train.constraint=lagrangian
  - scenario.gds.count=4
  - scenario.offload.max_offload=2
  - eval.episodes=200
grid:
  - key: scenario.reward.d_max_m
    values: [800, 600, 1000, 400, 200, 100]
