# Paper Fig. 3: classification accuracy vs the path-deviation requirement d_max (K = 4, U = 2).
#   marl-uav sweep --config configs/experiments/dmax_sweep.yaml --workers 2
#   marl-uav plot --results runs/dmax_sweep/results.json
name: dmax_sweep
description: "Fig. 3: accuracy vs d_max in {400, 600, 800, 1000} m, K=4, U=2"
base: null
methods: [hdrl_moe, hdrl, hdrl_ue, ft, gi]
seeds: [0, 1, 2]
# d_max must shape training, not only the evaluation: with the paper's fixed λ every d_max would
# train the same policy (a flat Fig. 3). The Lagrangian mode adapts λ by dual ascent on
# (d_dev − d_max) so each grid point is trained against its own requirement.
overrides:
  - train.constraint=lagrangian
  - scenario.gds.count=4
  - scenario.offload.max_offload=2
  - eval.episodes=200
grid:
  - key: scenario.reward.d_max_m
    values: [400, 600, 800, 1000]
