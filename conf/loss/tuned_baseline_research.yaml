# Stereo + Inv. Depth Smoothness with the smoothness weight found by the weight search at the research preset's
# geometry (64x208, 600-step trials, hparams_search=baseline_weights, 2026-12-16: best of the first 5 of 8 trials;
# docs/benchmarks.md, "The weight search"). The paper's 13 stops depth learning at this size in these units.
_target_: selfsup_geo.losses.CompositeLoss
_recursive_: false
terms:
  photometric: {weight: 1.0, stereo: true, temporal: true, ssim_weight: 0.0, intensity_scale: 1.02, channel_reduction: sum}  # L_P in Depth-VO-Feat units
  inv_depth_smoothness: {weight: 0.49, alpha: 1.0, beta: 1.0, weighting: gradient_magnitude}
