# tuned_full_research_minrep with L_P at weight 2: the per-pixel minimum is one mean where the paper's L_P adds two
# (stereo + temporal), so weight 2 keeps the balance of L_P against the priors that the weights were tuned for.
defaults:
  - tuned_full_research_minrep
  - _self_

terms:
  photometric: {weight: 2.0}
