# A bound between the full model and bound (b): tuned_full_research with L_DN at 2, scale-invariant, fed NormalNet's
# normals except on the true fronto-parallel surfaces (within 30 degrees), where the true normals stand in: what
# NormalNet right on just those surfaces would give the depth (selfsup_geo/losses/bounds.py). Reads normals_gt.
_target_: selfsup_geo.losses.CompositeLoss
_recursive_: false
terms:
  photometric: {weight: 1.0, stereo: true, temporal: true, ssim_weight: 0.0, intensity_scale: 1.02, channel_reduction: sum}  # L_P in Depth-VO-Feat units
  depth_normal_region_oracle: {weight: 2.0, region: fronto, tilt_deg: 30.0, alpha: 1.0, beta: 1.0, scale_invariant: true}
  normal_direction: {weight: 1.0, detach_target: true}                         # L_N, sign only
  normal_smoothness: {weight: 0.7}                                             # L_NS
  depth_temporal: {weight: 1.0}                                                # L_DC
  normal_temporal: {weight: 0.01}                                              # L_NC
