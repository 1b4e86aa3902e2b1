# Stereo + Normal + Temporal with the best of the full model's weight search at the research preset
# (hparams_search=full_weights, 4 random trials of 600 steps scored on 200 validation images; docs/benchmarks.md,
# "Both weight searches with the same trials"): validation abs_rel 0.240 against 0.2457 for tuned_full_research and
# 0.248 for the baseline's best. At the preset's 3000 steps it does not hold: test abs_rel 0.214 against 0.203 for
# tuned_baseline_research and 0.207 for tuned_full_research (seeds 0-1; its depth is regularised too little), while
# its NormalNet is the best measured, 43.0 deg (docs/benchmarks.md, "The searched point at the preset's 3000 steps").
_target_: selfsup_geo.losses.CompositeLoss
_recursive_: false
terms:
  photometric: {weight: 1.0, stereo: true, temporal: true, ssim_weight: 0.0, intensity_scale: 1.02, channel_reduction: sum}  # L_P in Depth-VO-Feat units
  depth_normal: {weight: 0.188, alpha: 1.0, beta: 1.0}                       # L_DN
  normal_direction: {weight: 6.81, detach_target: true}                      # L_N
  normal_smoothness: {weight: 4.37}                                          # L_NS
  depth_temporal: {weight: 0.197}                                            # L_DC
  normal_temporal: {weight: 0.00203}                                         # L_NC
