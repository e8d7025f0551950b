# FT: the UAV follows the reference path; the MoE inference actors are learned.
train:
  method: ft
