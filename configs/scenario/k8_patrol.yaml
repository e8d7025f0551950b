# K = 8 GDs (U = K/2 as in the paper's K sweep) under a rectangular patrol route instead of the
# circle: start -> the four corners in order -> end, 1.67 km (the mission can fly 1.76 km).
gds:
  count: 8
offload:
  max_offload: 4
path:
  kind: waypoints
  waypoints:
    - [-200.0, 200.0]
    - [-200.0, 550.0]
    - [200.0, 550.0]
    - [200.0, 200.0]
