# Companion of dmax_sweep (ours): in this geometry a flight that serves any GD costs
# d_dev <= ~370 m and the worst out-and-back flight ~770 m (`service_deviations`, docs/evaluation.md),
# so the paper's d_max in {400..1000} m hardly binds. This grid is where the requirement bites.
#   marl-uav sweep --config configs/experiments/dmax_binding_sweep.yaml --workers 2
name: dmax_binding_sweep
description: "accuracy vs a binding d_max in {100, 200, 300, 400} m, K=4, U=2 (Lagrangian constraint)"
base: null
methods: [hdrl_moe, hdrl, hdrl_ue, ft, gi]
seeds: [0, 1, 2]
overrides:
  - train.constraint=lagrangian
  - scenario.gds.count=4
  - scenario.offload.max_offload=2
  - eval.episodes=200
grid:
  - key: scenario.reward.d_max_m
    values: [100, 200, 300, 400]
