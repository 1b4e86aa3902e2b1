# Stereo + Inv. Depth Smoothness with the best of the baseline's weight search at the research preset
# (hparams_search=baseline_weights, the same 4 random trials as the full model's search, 600 steps, 200 validation
# images; docs/benchmarks.md, "Both weight searches with the same trials"): validation abs_rel 0.2479, the same as
# tuned_baseline_research's 0.49 (0.2477) under the same settings.
_target_: selfsup_geo.losses.CompositeLoss
_recursive_: false
terms:
  photometric: {weight: 1.0, stereo: true, temporal: true, ssim_weight: 0.0, intensity_scale: 1.02, channel_reduction: sum}  # L_P in Depth-VO-Feat units
  inv_depth_smoothness: {weight: 0.188, alpha: 1.0, beta: 1.0, weighting: gradient_magnitude}
