# Bound (b): Stereo + L_DN fed the synthetic world's ground-truth normals instead of NormalNet's, at the weight
# loss=stereo_normal gives L_DN: what a perfect NormalNet would give the depth through the paper's consistency term.
# Needs `normals_gt` in the batch (the synthetic world has it); not a self-supervised loss.
_target_: selfsup_geo.losses.CompositeLoss
_recursive_: false
terms:
  photometric: {weight: 1.0, stereo: true, temporal: true, ssim_weight: 0.0, intensity_scale: 1.02, channel_reduction: sum}  # L_P in Depth-VO-Feat units
  depth_normal_gt: {weight: 13.0, alpha: 1.0, beta: 1.0}   # L_DN with N = the ground-truth normals
