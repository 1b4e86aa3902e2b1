# Stereo + inverse-depth curvature (beyond the paper): tuned_baseline_research with its first-order smoothness
# replaced by the second-order one (inv_depth_curvature), which is zero on every plane, not only fronto-parallel
# ones: the planar prior without normals, the control for what NormalNet adds.
_target_: selfsup_geo.losses.CompositeLoss
_recursive_: false
terms:
  photometric: {weight: 1.0, stereo: true, temporal: true, ssim_weight: 0.0, intensity_scale: 1.02, channel_reduction: sum}  # L_P in Depth-VO-Feat units
  inv_depth_curvature: {weight: 0.49, alpha: 1.0, beta: 1.0}
