# The per-GD factorised critic (issue 21; docs/training.md, "The factorised critic"): Q = V(context,
# θ) + Σ_k g(context, θ, GD k's features, GD k's action) with one g shared by all GDs, and the
# gating step's exact top-U of per-GD marginal values. Combine with a method or a scenario, e.g.
#   marl-uav train --config configs/train/factorised.yaml --set scenario.gds.count=8 --set scenario.offload.max_offload=4 --out DIR
# The flat critic (one MLP over [o, ã], the paper's) stays the default: train.critic_arch=flat.
train:
  nets:
    critic_arch: factorised
