# @package model
# Learning rate divided by 10 at set optimiser steps.
scheduler:
  _target_: torch.optim.lr_scheduler.MultiStepLR
  _partial_: true
  milestones: [160]
  gamma: 0.1
scheduler_interval: step
