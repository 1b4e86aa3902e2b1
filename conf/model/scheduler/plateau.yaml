# @package model
# Learning rate divided by 10 when the validation loss stops improving (the paper divides "when the training
# loss converges"). Checked at each validation.
scheduler:
  _target_: torch.optim.lr_scheduler.ReduceLROnPlateau
  _partial_: true
  mode: min
  factor: 0.1
  patience: 3
scheduler_interval: epoch
scheduler_monitor: val/loss
