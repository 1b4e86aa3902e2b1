# tuned_full_research with the photometric refinement(s) of docs/losses.md "Photometric refinements" switched on,
# for measuring what each is worth on the moving street (docs/benchmarks.md).
defaults:
  - tuned_full_research
  - _self_

terms:
  photometric: {min_reprojection: true, automask: true, occlusion_mask: true}
