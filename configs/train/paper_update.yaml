# The paper's update path (Algorithm 1 as stated), bit-identical to the trainer before the
# learning switches existed: combine with any method, e.g.
#   marl-uav train --config configs/train/paper_update.yaml --set train.method=ft --out DIR
train:
  relaxation: softmax
  consistent_decisions: false
  critic_phase: false
  critic_reference: false
  critic_fingerprint: false
  deviation_timing: slot
  critic_target: one_step
  reward_baseline: none
  gating_step: 0.0
  heading_encoding: angle
  heading_head: absolute
