# Stereo + Inv. Depth Smoothness, the paper's baseline (Table I, first of its rows).
# The prior takes L_DN's weight (13) and edge weight G(p): L_DN with N = (0, 0, -1) is exactly this term,
# so the baseline differs from Stereo+Normal only in the prior.
_target_: selfsup_geo.losses.CompositeLoss
_recursive_: false
terms:
  photometric: {weight: 1.0, stereo: true, temporal: true, ssim_weight: 0.0, intensity_scale: 1.02, channel_reduction: sum}  # L_P in Depth-VO-Feat units
  inv_depth_smoothness: {weight: 13.0, alpha: 1.0, beta: 1.0, weighting: gradient_magnitude}
