# HDRL-UE: HDRL-MoE without the local entropies in the observation.
scenario:
  observation:
    observe_entropy: false
train:
  team:
    heading: learned
    router: learned
    experts: learned
    inference_net: moe
    critics: unified
