# Stereo + Normal (Table I) at the research preset's geometry: tuned_full_research without the temporal consistency
# terms L_DC and L_NC, so that the Stereo + Normal row differs from the full model's in exactly those two terms (and
# from the tuned baseline in L_DN, L_N and L_NS in place of the inverse-depth smoothness).
_target_: selfsup_geo.losses.CompositeLoss
_recursive_: false
terms:
  photometric: {weight: 1.0, stereo: true, temporal: true, ssim_weight: 0.0, intensity_scale: 1.02, channel_reduction: sum}  # L_P in Depth-VO-Feat units
  depth_normal: {weight: 0.49, alpha: 1.0, beta: 1.0}                          # L_DN
  normal_direction: {weight: 1.0, detach_target: true}                         # L_N, sign only
  normal_smoothness: {weight: 0.7}                                             # L_NS
