# Constrained mode: state only d_max; λ follows dual ascent on (d_dev − d_max)/d_max.
scenario:
  reward:
    d_max_m: 600.0
train:
  objective:
    constraint: lagrangian
    lagrange_lr: 0.05
