# @package _global_
# The CPU-sized synthetic run: the defaults, spelled out, as a starting point for your own experiments.
defaults:
  - override /model: small
  - override /loss: tuned_full_research
  - override /trainer: cpu

data:
  height: 128
  width: 416
  batch_size: 4
trainer:
  max_steps: 200
