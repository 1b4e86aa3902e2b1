# The paper's nets: ResNet50-1by2 encoders, bilinear-upsampling + skip + conv/BN/ReLU decoders, and the
# Depth-VO-Feat PoseNet. Adam (0.9, 0.999, 1e-8), lr 1e-3, divided by 10 when the loss plateaus.
defaults:
  - optimizer: adam
  - scheduler: plateau

_target_: selfsup_geo.lightning.SelfSupGeoModule
depth_net:
  _target_: selfsup_geo.models.DepthNet
  encoder: resnet50_1by2
  decoder: skip_conv
  scales: [0]
  max_inv_depth: 1.0
  init_inv_depth: 0.05   # 20 m: start far, where disparities are a few pixels
normal_net:
  _target_: selfsup_geo.models.NormalNet
  encoder: resnet50_1by2
  decoder: skip_conv
  scales: [0]
pose_net:
  _target_: selfsup_geo.models.PoseNet
min_depth: 1.0e-3
max_depth: 80.0
loss_in_float32: true
loss_scales: 4          # image-pyramid levels of the loss
# NHWC-strided nets: a CPU training step in 0.72-0.77x the time (docs/benchmarks.md); on a GPU,
# benchmarks/gpu_bench.py measures both layouts.
channels_last: true
