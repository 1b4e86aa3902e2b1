# @package _global_
# The paper's setting on KITTI: 160x608 input, ResNet50-1by2 nets, the full loss with weights
# [1, 13, 1, 0.7, 1, 0.01], Adam 1e-3 divided by 10 on plateau, batch 8, on a GPU; trained on eigen_zhou and
# evaluated during training with the Eigen depth protocol (and the stereo 2015 normals when present).
#   python -m selfsup_geo.train experiment=paper_kitti data.root=/path/to/kitti_raw
defaults:
  - override /data: kitti_eigen
  - override /model: paper
  - override /loss: full
  - override /trainer: gpu
  - override /callbacks: kitti

data:
  height: 160
  width: 608
  batch_size: 8
trainer:
  max_steps: 200000
  val_check_interval: 2000
