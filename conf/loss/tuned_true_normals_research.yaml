# Bound (b) at the tuned weight: Stereo + L_DN fed the ground-truth normals, L_DN at tuned_full_research's weight.
_target_: selfsup_geo.losses.CompositeLoss
_recursive_: false
terms:
  photometric: {weight: 1.0, stereo: true, temporal: true, ssim_weight: 0.0, intensity_scale: 1.02, channel_reduction: sum}  # L_P in Depth-VO-Feat units
  depth_normal_gt: {weight: 0.49, alpha: 1.0, beta: 1.0}
