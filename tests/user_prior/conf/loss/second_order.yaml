# Stereo + second-order smoothness: the baseline with its prior swapped for the user's own term.
_target_: selfsup_geo.losses.CompositeLoss
_recursive_: false
terms:
  photometric: {weight: 1.0}
  second_order: {_target_: user_prior.second_order.SecondOrderSmoothness, weight: 13.0}
