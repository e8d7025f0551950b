# Ablation of the unified critic: each agent group (uav, router, experts) learns from its own
# critic that sees only its own part of the joint action.
train:
  team:
    heading: learned
    router: learned
    experts: learned
    inference_net: moe
    critics: decentralised
