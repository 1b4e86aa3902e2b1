# Stereo + Normal (Table I): the full model without the temporal consistency terms L_DC and L_NC.
_target_: selfsup_geo.losses.CompositeLoss
_recursive_: false
terms:
  photometric: {weight: 1.0, stereo: true, temporal: true, ssim_weight: 0.0, intensity_scale: 1.02, channel_reduction: sum}  # L_P in Depth-VO-Feat units
  depth_normal: {weight: 13.0, alpha: 1.0, beta: 1.0}                         # L_DN
  normal_direction: {weight: 1.0, detach_target: false}                       # L_N
  normal_smoothness: {weight: 0.7}                                            # L_NS
