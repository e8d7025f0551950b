# `marl-uav run --config configs/tradeoff.yaml`: the main job on the trade-off preset
# (configs/scenario/tradeoff.yaml, repeated here under `scenario:` — a test keeps the two equal;
# docs/results/tradeoff.md has its bounds). Training and evaluation as configs/default.yaml.
scenario:
  seed: 3
  gds:
    count: 6
  offload:
    max_offload: 2
    ratios: [0.0, 0.01, 0.02, 0.04]
    payload_bits: 60.0e+6
  channel:
    model: log_distance
    path_loss_exponent: 5.0
    ref_distance_m: 100.0
  data:
    table: shipped_low_ratio
train:
  team:                 # HDRL-MoE (the default team, as configs/default.yaml)
    heading: learned
    router: learned
    experts: learned
    inference_net: moe
    critics: unified
  loop:
    episodes: 5000
    seed: 0
eval:
  episodes: 200
  split: test
run:
  methods: [hdrl_moe, ft, gi]
