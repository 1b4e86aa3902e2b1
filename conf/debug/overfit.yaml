# @package _global_
# Train on one batch again and again: the loss should go down fast.
trainer:
  overfit_batches: 1
  max_steps: 300
  val_check_interval: 100
  num_sanity_val_steps: 0
data:
  augment: false
