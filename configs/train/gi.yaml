# GI: learned trajectory; top-U local-entropy router; each selected GD takes the largest ω its
# current rate supports over the window.
train:
  method: gi
