# tuned_full_research with auto-masking of the temporal view only: the stereo pair is taken at one instant, so
# independently moving cars do not break its warp. Measured (docs/benchmarks.md, the moving street, 3 seeds): worse
# than masking both views, +0.038 abs_rel against the reference, no gain on the moving cars.
defaults:
  - tuned_full_research
  - _self_

terms:
  photometric: {automask: true, automask_views: [temporal]}
