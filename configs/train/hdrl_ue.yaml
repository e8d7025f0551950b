# HDRL-UE: HDRL-MoE without the local entropies in the observation.
train:
  method: hdrl_ue
