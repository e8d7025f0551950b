# The paper's update path (Algorithm 1 as stated), bit-identical to the paper-path runs in
# docs/results: combine with any team, e.g.
#   marl-uav train --config configs/train/paper_update.yaml --set train.team.heading=reference_follower --out DIR
train:
  update:
    update_path: paper
