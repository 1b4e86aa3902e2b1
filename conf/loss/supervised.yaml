# Bound (a): the same nets trained on the synthetic world's ground truth (log-depth L1 for DepthNet, cosine
# distance for NormalNet): what the nets can reach at the budget. Needs `depth_gt` and `normals_gt` in the batch.
_target_: selfsup_geo.losses.CompositeLoss
_recursive_: false
terms:
  supervised_depth: {weight: 1.0}
  supervised_normals: {weight: 1.0}
