"""The split-CNN pipeline (torch): datasets, the split ResNet-18, compression, training
(`marl-uav prepare`) and building a logit table from the model. The table format itself, which
the simulator reads, is `marl_uav.logits` (numpy only)."""
