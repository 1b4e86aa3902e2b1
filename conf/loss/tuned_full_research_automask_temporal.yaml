# tuned_full_research with auto-masking of the temporal view only: the stereo pair is taken at one instant, so
# independently moving cars do not break its warp, and auto-masking it drops only static low-texture pixels
# (docs/benchmarks.md, the moving street: 30% of the stereo view's pixels at the exact depth).
defaults:
  - tuned_full_research
  - _self_

terms:
  photometric: {automask: true, automask_views: [temporal]}
