# The tuned full model (tuned_full_research) with L_DN at 2, scale-invariant, and the fronto-parallel alternative:
# per neighbour pair, the residual of whichever plane explains the depth better, NormalNet's or the fronto-parallel
# one (docs/losses.md, "Two plane hypotheses"). At the research preset NormalNet is 80 degrees off on the
# fronto-parallel surfaces, where the baseline's fronto-parallel prior is right within 30 (docs/benchmarks.md).
_target_: selfsup_geo.losses.CompositeLoss
_recursive_: false
terms:
  photometric: {weight: 1.0, stereo: true, temporal: true, ssim_weight: 0.0, intensity_scale: 1.02, channel_reduction: sum}  # L_P in Depth-VO-Feat units
  depth_normal: {weight: 2.0, alpha: 1.0, beta: 1.0, scale_invariant: true, plane_alternatives: [fronto_parallel]}  # L_DN
  normal_direction: {weight: 1.0, detach_target: true}                         # L_N, sign only
  normal_smoothness: {weight: 0.7}                                             # L_NS
  depth_temporal: {weight: 1.0}                                                # L_DC
  normal_temporal: {weight: 0.01}                                              # L_NC
