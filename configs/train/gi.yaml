# GI: learned trajectory; top-U local-entropy router; each selected GD takes the largest ω its
# current rate supports over the window.
train:
  team:
    heading: learned
    router: greedy_entropy
    experts: max_feasible
    inference_net: moe
    critics: unified
