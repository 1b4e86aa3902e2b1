# Checkpoints in <run dir>/checkpoints: last.ckpt every `checkpoint_every_n_steps` optimiser steps (top-level key
# in conf/train.yaml; and at the end), and the best one by val/abs_rel. Written atomically (trainer.plugins).
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "best-step{step:07d}"
  monitor: val/abs_rel
  mode: min
  save_top_k: 1
  save_last: false
  auto_insert_metric_name: false
last_checkpoint:
  _target_: selfsup_geo.lightning.reliability.LastCheckpoint   # a ModelCheckpoint that also writes at the end
  dirpath: ${paths.output_dir}/checkpoints
  every_n_train_steps: ${checkpoint_every_n_steps}
  save_top_k: 0
  save_last: true
  enable_version_counter: false   # always last.ckpt (never last-v1.ckpt), so that ckpt_path=last finds it
progress_bar:
  _target_: lightning.pytorch.callbacks.RichProgressBar
model_summary:
  _target_: lightning.pytorch.callbacks.RichModelSummary
  max_depth: 2
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
# A grid of image / depth / normals / normals from depth / ground truth / loss maps, to TensorBoard and to
# <run dir>/visualizations/*.png, every `every_n_steps` optimiser steps and at each validation (docs/usage.md).
visualization:
  _target_: selfsup_geo.lightning.visualization.VisualizationCallback
  every_n_steps: 500
  num_images: 2
  at_validation: true
  columns: 4          # panels per line; each image's panels wrap onto several lines
# Every validation's val/abs_rel and normal errors against the step: <run dir>/learning_curves.{csv,png}, and
# plateau.json at the end (relative improvement over the last quarter of training; docs/training.md).
learning_curves:
  _target_: selfsup_geo.lightning.curves.LearningCurves
  metrics: [val/abs_rel, val/normals_net_mean, val/normals_from_depth_mean]
