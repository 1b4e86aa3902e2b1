# tuned_full_research plus the inverse depth's curvature (inv_depth_curvature, beyond the paper): second differences
# of 1/D, zero on every plane whatever its tilt, so it smooths pixel-scale roughness without the fronto-parallel
# bias of first-order smoothness. Why: the trained depth's normals are rough at pixel scale (docs/benchmarks.md,
# "What the test split gives away"), and every teacher of NormalNet is a derivative of that depth.
_target_: selfsup_geo.losses.CompositeLoss
_recursive_: false
terms:
  photometric: {weight: 1.0, stereo: true, temporal: true, ssim_weight: 0.0, intensity_scale: 1.02, channel_reduction: sum}  # L_P in Depth-VO-Feat units
  depth_normal: {weight: 0.49, alpha: 1.0, beta: 1.0}                          # L_DN
  normal_direction: {weight: 1.0, detach_target: true}                         # L_N, sign only
  normal_smoothness: {weight: 0.7}                                             # L_NS
  depth_temporal: {weight: 1.0}                                                # L_DC
  normal_temporal: {weight: 0.01}                                              # L_NC
  inv_depth_curvature: {weight: 0.49, alpha: 1.0, beta: 1.0}                   # second-order 1/D prior
