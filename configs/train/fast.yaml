# Speed knob: collect 4 episodes per batched sim rollout, then 4 updates (slightly off-policy;
# annealing follows the first episode of each chunk). The paper's loop is episodes_per_collect: 1.
train:
  loop:
    episodes_per_collect: 4
