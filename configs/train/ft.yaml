# FT: the UAV follows the reference path; the MoE inference actors are learned.
train:
  team:
    heading: reference_follower
    router: learned
    experts: learned
    inference_net: moe
    critics: unified
