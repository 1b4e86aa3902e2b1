# The tuned full model with L_DN at 2, scale-invariant, and three fixed plane hypotheses beside NormalNet's: the
# fronto-parallel plane, the ground and the walls along the street (camera-frame axes: a camera held level and
# looking along the street, as a car's is). Per neighbour pair the plane that predicts the depth best is the term
# (docs/losses.md, "Plane hypotheses"). Beyond the paper; it assumes street scenes.
_target_: selfsup_geo.losses.CompositeLoss
_recursive_: false
terms:
  photometric: {weight: 1.0, stereo: true, temporal: true, ssim_weight: 0.0, intensity_scale: 1.02, channel_reduction: sum}  # L_P in Depth-VO-Feat units
  depth_normal: {weight: 2.0, alpha: 1.0, beta: 1.0, scale_invariant: true, plane_alternatives: [fronto_parallel, ground, side]}  # L_DN
  normal_direction: {weight: 1.0, detach_target: true}                         # L_N, sign only
  normal_smoothness: {weight: 0.7}                                             # L_NS
  depth_temporal: {weight: 1.0}                                                # L_DC
  normal_temporal: {weight: 0.01}                                              # L_NC
