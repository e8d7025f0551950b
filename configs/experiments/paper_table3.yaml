# Paper Table III (§V-B): HDRL-MoE's sensitivity to its hyper-parameters on the paper's scenario
# (K = 4, U = 2, d_max = 0.8 km, fixed λ): the default (Table II) and each of the paper's 18
# one-at-a-time changes, three seeds, the default update path. (The paper-path default is
# docs/results/default_table.json's HDRL-MoE row.)
#   marl-uav sweep --config configs/experiments/paper_table3.yaml --workers 2
name: paper_table3
description: "Table III, paper's scenario: HDRL-MoE, one hyper-parameter changed at a time"
base: null
methods: [hdrl_moe]
seeds: [0, 1, 2]
overrides:
  - scenario.gds.count=4
  - scenario.offload.max_offload=2
  - scenario.reward.d_max_m=800
  - eval.episodes=200
grid: []
variants:
  - {}
  - {train.tau_xi0: 0.3}
  - {train.tau_xi0: 1.0}
  - {train.tau_xi0: 3.0}
  - {train.tau_omega0: 0.3}
  - {train.tau_omega0: 1.0}
  - {train.tau_omega0: 3.0}
  - {train.lr_actor: 1.0e-5}
  - {train.lr_actor: 5.0e-4}
  - {train.lr_actor: 1.0e-3}
  - {train.lr_critic: 1.0e-4}
  - {train.lr_critic: 5.0e-4}
  - {train.lr_critic: 1.0e-2}
  - {train.heading_noise_var0: 0.01}
  - {train.heading_noise_var0: 0.05}
  - {train.heading_noise_var0: 0.5}
  - {train.decay: 0.95}
  - {train.decay: 0.99}
  - {train.decay: 0.999}
