# CPU-sized nets: ResNet18-style encoders with the paper's skip-conv decoder.
defaults:
  - optimizer: adam
  - scheduler: multistep

_target_: selfsup_geo.lightning.SelfSupGeoModule
depth_net:
  _target_: selfsup_geo.models.DepthNet
  encoder: resnet18_small
  decoder: skip_conv
  scales: [0]
  max_inv_depth: 1.0
  init_inv_depth: 0.05   # 20 m: start far, where disparities are a few pixels
normal_net:
  _target_: selfsup_geo.models.NormalNet
  encoder: resnet18_small
  decoder: skip_conv
  scales: [0]
pose_net:
  _target_: selfsup_geo.models.PoseNet
  translation_scale: 1.0
  rotation_scale: 0.01
min_depth: 1.0e-3
max_depth: 80.0
loss_in_float32: true
loss_scales: 4          # image-pyramid levels of the loss
# NHWC-strided nets: a CPU training step in 0.72-0.77x the time (docs/benchmarks.md); on a GPU,
# benchmarks/gpu_bench.py measures both layouts.
channels_last: true
