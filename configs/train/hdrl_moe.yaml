# HDRL-MoE (the paper's method, the default team): learned UAV, gating and K experts, one
# unified critic.
train:
  team:
    heading: learned
    router: learned
    experts: learned
    inference_net: moe
    critics: unified
