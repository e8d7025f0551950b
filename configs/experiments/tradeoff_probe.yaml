# Diagnostic (validation split, one seed): on the trade-off scenario no learned UAV leaves the duty
# path (d_dev ≈ 21 m, tradeoff_main) although the trajectory bound says flying is worth +0.94
# points there. Is it the residual penalty that keeps it home (train.heading_residual_penalty,
# chosen on the paper's scenario where flying is worth nothing), or the critic? HDRL-MoE with
# the default and with no penalty; the evaluation reads the validation split, never test.
#   marl-uav sweep --config configs/experiments/tradeoff_probe.yaml
name: tradeoff_probe
description: "diagnostic, trade-off scenario, validation split: HDRL-MoE with and without the heading residual penalty"
base: ../tradeoff.yaml
methods: [hdrl_moe]
seeds: [0]
overrides:
  - eval.episodes=200
  - eval.split=val
grid: []
variants:
  - {}
  - {train.heading_residual_penalty: 0.0}
