# @package _global_
# One training and one validation batch, no checkpoints or logs: checks that everything is wired.
defaults:
  - override /logger: none

trainer:
  fast_dev_run: true
  max_steps: 1
callbacks:
  lr_monitor: null   # needs a logger
test: false
data:
  num_workers: 0
