# The shipped table's build: `marl-uav prepare --dataset fashion-mnist` (Debian's
# dataset-fashion-mnist files). Values only; PrepareConfig (marl_uav/inference/config.py)
# documents every field; docs/inference.md explains the choices and their measured cost.
dataset: fashion-mnist
data_dir: null
classifier_train_size: 5000
drl_train_size: 5000
val_size: 1000
test_size: 1000
split_seed: 0
ratios: [0.0, 0.2, 0.4, 0.55]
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
