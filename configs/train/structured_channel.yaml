# The structured learner (configs/train/structured.yaml) plus what the router and experts need
# where the channel decides (ours, issue 21 items 3 and 5; docs/results/structured_learner.md):
# each GD's channel outlook for the period on the duty path in o[n] (causal), and experts that
# choose only the ratios that outlook says fit. For the trade-off scenario, e.g.
#   marl-uav train --config configs/tradeoff.yaml --set ... (see the results file for the command)
scenario:
  observation:
    extra_features: true
    outlook: true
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
    expert_mask: outlook
