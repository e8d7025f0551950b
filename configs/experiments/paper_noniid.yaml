# Paper Fig. 4 (§V-D) on the paper's scenario: non-IID data (each GD's stream sorted by
# local entropy, GD 1 hardest), d_max = 0.8 km, fixed λ: flights, per-GD offload shares and
# accuracy of every method, three seeds, the default update path.
#   marl-uav sweep --config configs/experiments/paper_noniid.yaml --workers 2
name: paper_noniid
description: "Fig. 4, paper's scenario, K=4, U=2: non-IID streams"
base: null
methods: [hdrl_moe, hdrl, hdrl_ue, ft, gi, decentralised]
seeds: [0, 1, 2]
overrides:
  - scenario.gds.count=4
  - scenario.offload.max_offload=2
  - scenario.reward.d_max_m=800
  - scenario.data.stream=non_iid
  - eval.episodes=200
grid: []
