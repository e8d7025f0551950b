# The paper's setting (§V-A): STL-10 at 96×96, standard ResNet-18 widths, ImageNet stem.
# Needs the STL-10 binary release under data/stl10_binary/ (or --data-dir) and, realistically, a GPU.
dataset: stl10
data_dir: null
classifier_train_size: 5000
drl_train_size: 5000
val_size: 1000
test_size: 1000
split_seed: 0
ratios: [0.0, 0.2, 0.4, 0.55]
widths: [64, 128, 256, 512]
stem: imagenet
stem_stride: 1
local_pool: 1
split_act: tanh  # relu = the unmodified ResNet-18 (flat accuracy over ω on Fashion-MNIST, see docs/inference.md)
epochs_full: 60
epochs_uav: 20
epochs_local: 30
batch_size: 128
lr: 0.05
weight_decay: 0.0005
augment: true
device: auto
threads: 0
seed: 0
