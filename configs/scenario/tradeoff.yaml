# The trade-off preset (issue 10, docs/results/tradeoff.md): a scenario where both of the paper's
# trade-offs exist — flying closer to a GD buys uplink, and a larger ratio buys accuracy at the
# cost of bits. Calibrated with `marl-uav bounds` alone (no trained policy):
#   marl-uav bounds --config configs/scenario/tradeoff.yaml --d-max 50,100,200,300,400,800
# Values only; every field is documented on its dataclass (marl_uav/config.py).
seed: 3                          # placement seed (the default; K = 6 draws other positions than K = 4)
gds:
  count: 6                       # K = 6, U = 2: a routing choice the channel can decide
offload:
  max_offload: 2
  ratios: [0.0, 0.01, 0.02, 0.04]  # the low-ratio table's Ω: each step buys accuracy (sign test)
  payload_bits: 60.0e+6          # D: ω·D = 0.6 / 1.2 / 2.4 Mbit
channel:
  model: log_distance            # free space to d0 = H, then exponent 5 (obstructed urban links)
  path_loss_exponent: 5.0
  ref_distance_m: 100.0
data:
  table: shipped_low_ratio       # marl_uav/data/fashion_mnist_low_ratio_table.npz
