# @package _global_
# The research preset: runs that reach a plateau on two CPU cores, for comparing priors (docs/training.md,
# docs/benchmarks.md "The paper's claims"). 64x208 input (KITTI's aspect ratio), small nets, batch 4, the
# render cache, and lr / 10 at 60% and again at 85% of the steps (the paper divides by 10 "when the loss
# converges"); validation every 250 steps on 64 images draws the learning curves (<run dir>/learning_curves.png)
# and plateau.json says whether the last quarter still improved val/abs_rel by 3% or more.
#   python -m selfsup_geo.train experiment=research_cpu loss=baseline
defaults:
  - override /model: small
  - override /trainer: cpu

data:
  height: 64
  width: 208
  batch_size: 4
  num_train: 2000
  num_val: 64
  num_test: 1000          # the ablation scores these: 1000 resolve 1.5% of abs_rel between two runs, 200 only 3%
trainer:
  max_steps: 3000
  val_check_interval: 250
model:
  scheduler:
    milestones: [1800, 2550]
validate_untrained: false
callbacks:
  visualization:
    every_n_steps: 1000
