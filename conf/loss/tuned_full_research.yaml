# Stereo + Normal + Temporal at the research preset's geometry, tuned alike with the baseline as far as measured:
# L_DN takes the baseline's searched weight (the paper's own rule: L_DN with N = (0, 0, -1) is that prior), and
# L_N's target is detached from the depth (one-batch overfits, docs/benchmarks.md: with L_N pulling the depth,
# whose gradient grows like D on the sky, depth does not learn in these units at any L_DN weight tried).
# The other weights are the paper's.
_target_: selfsup_geo.losses.CompositeLoss
_recursive_: false
terms:
  photometric: {weight: 1.0, stereo: true, temporal: true, ssim_weight: 0.0, intensity_scale: 1.02, channel_reduction: sum}  # L_P in Depth-VO-Feat units
  depth_normal: {weight: 0.49, alpha: 1.0, beta: 1.0}                          # L_DN
  normal_direction: {weight: 1.0, detach_target: true}                         # L_N, sign only
  normal_smoothness: {weight: 0.7}                                             # L_NS
  depth_temporal: {weight: 1.0}                                                # L_DC
  normal_temporal: {weight: 0.01}                                              # L_NC
