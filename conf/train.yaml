# python -m selfsup_geo.train [group=option ...] [key=value ...]
# Groups: data, model (with model/optimizer, model/scheduler), loss, trainer, callbacks, logger, paths,
# experiment, debug. `python -m selfsup_geo.train --help` lists the options of each group.
defaults:
  - data: synthetic
  - model: small
  - loss: full
  - trainer: cpu
  - callbacks: default
  - logger: default
  - paths: default
  - hydra: default
  - _self_
  - experiment: null
  - debug: null

task_name: train
# Seed for torch, numpy and dataloader workers (Lightning's seed_everything); null leaves them unseeded.
seed: 42
# Resume: a checkpoint path, or "last" for the newest last.ckpt of this run directory.
ckpt_path: null
# Validate the untrained net first (logged as untrained/*), and evaluate the best checkpoint on the test split
# after training (test/*).
validate_untrained: true
test: true
# What main() returns, for sweepers (lower is better).
optimized_metric: val/abs_rel
