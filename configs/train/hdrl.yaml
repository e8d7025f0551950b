# HDRL baseline: one monolithic inference network (all K offload logits and K·|Ω| ratio logits
# from shared layers), no gating, no masking.
train:
  team:
    heading: learned
    router: learned
    experts: learned
    inference_net: monolithic
    critics: unified
