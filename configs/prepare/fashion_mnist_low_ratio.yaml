# The second shipped table, the low-ratio regime (marl_uav/data/fashion_mnist_low_ratio_table.npz):
# `marl-uav prepare --config configs/prepare/fashion_mnist_low_ratio.yaml`. Same build as
# fashion_mnist.yaml (the full stage is the shipped one, epoch for epoch) except Ω, which is cut
# to the few percent of z where Fashion-MNIST's UAV accuracy still rises (docs/inference.md,
# `marl-uav probe-ratios`), and the validation and test splits, 5,000 samples each, so that a
# ratio step of ~1 point is more than the split's sampling noise (sign test). Values only;
# PrepareConfig (marl_uav/inference/config.py) documents every field.
dataset: fashion-mnist
data_dir: null
classifier_train_size: 5000
drl_train_size: 5000
val_size: 5000
test_size: 5000
split_seed: 0
ratios: [0.0, 0.01, 0.02, 0.04]
widths: [32, 64, 128, 256]
stem: auto
stem_stride: 2
local_pool: 1
split_act: tanh
epochs_full: 24
epochs_uav: 10
epochs_local: 30
batch_size: 128
lr: 0.05
weight_decay: 0.0005
augment: true
device: auto
threads: 1
seed: 0
