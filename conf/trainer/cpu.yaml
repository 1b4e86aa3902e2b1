# Default trainer for a 2-core CPU machine: about 10 minutes of training on the synthetic world.
_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
accelerator: cpu
devices: 1
precision: 32-true
max_steps: 200
max_epochs: -1
val_check_interval: 100
check_val_every_n_epoch: null
log_every_n_steps: 10
num_sanity_val_steps: 1
gradient_clip_val: null
deterministic: false
benchmark: false
# Every checkpoint write is atomic (temp file in the same folder, fsync, rename): a kill never corrupts last.ckpt.
plugins:
  - _target_: selfsup_geo.lightning.reliability.AtomicCheckpointIO
