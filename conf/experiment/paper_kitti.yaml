# @package _global_
# The paper's setting: 160x608 input, ResNet50-1by2 nets, the full loss with weights [1, 13, 1, 0.7, 1, 0.01],
# Adam 1e-3 divided by 10 on plateau, batch 8, on a GPU. Until the KITTI datamodule exists this trains on
# the synthetic world at the paper's resolution; with KITTI, add `data=kitti_eigen data.root=/path/to/kitti`.
defaults:
  - override /model: paper
  - override /loss: full
  - override /trainer: gpu

data:
  height: 160
  width: 608
  batch_size: 8
trainer:
  max_steps: 200000
  val_check_interval: 2000
