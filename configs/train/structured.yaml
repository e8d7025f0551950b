# HDRL-MoE with the structured learner (ours, issue 21; docs/results/structured_learner.md): the
# per-GD factorised critic, GD-equivariant router and experts (one network shared over GDs, any K)
# and the GDs' rates and positions in o[n]. Chosen on the validation split at K = 4, 8, 16 of the
# paper's scenario. Combine with a scenario or a K, e.g.
#   marl-uav train --config configs/train/structured.yaml --set scenario.gds.count=16 --set scenario.offload.max_offload=8 --out DIR
# The paper's learner (flat critic, separate experts) stays the default.
scenario:
  observation:
    extra_features: true
# Where U is large (U >= 8) add --set train.router_update=gating: the router then learns from the
# gating step alone (K = 32 of the paper's scenario, K = 16 of the trade-off scenario; at U = 2 it
# does not help; docs/results/structured_learner.md).
# Faster (issue 21's cost bars, same accuracy on validation and test): add --set train.actor_gd_rows=768,
# the actor step on 768 per-GD rows of the mini-batch; with it use router_update=gating at U >= 8
# (docs/results/structured_reruns.md).
train:
  nets:
    critic_arch: factorised
    actor_arch: equivariant
