# python -m selfsup_geo.train [group=option ...] [key=value ...]
# Groups: data, model (with model/optimizer, model/scheduler), loss, trainer, callbacks, logger, paths,
# experiment, debug. `python -m selfsup_geo.train --help` lists the options of each group.
defaults:
  - data: synthetic
  - model: small
  # The full model (all six terms) with the weights that learn at the CPU sizes (L_DN 0.49 from the search, L_N
  # detached; docs/benchmarks.md, "The main job"). loss=full is the paper's weights: at 128x416 and 200 steps
  # they hold the depth at val/abs_rel 0.99, against 0.27 with these.
  - loss: tuned_full_research
  - trainer: cpu
  - callbacks: default
  - logger: default
  - paths: default
  - hydra: default
  - _self_
  - experiment: null
  - hparams_search: null   # the paper's weight search (conf/hparams_search; needs the [sweep] extra)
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

# ---- reliability (docs/reliability.md) ----
# last.ckpt is written every N optimiser steps (and at the end), atomically: a run killed at any moment and
# restarted with `ckpt_path=last` (same run directory) loses at most the steps since the last write.
# glibc's malloc keeps the memory a step frees for the next step instead of unmapping it and page-faulting it in
# again (selfsup_geo/allocator.py): 0.75x the step at 160x608 and about 0.9x at 128x416 on a 2-core CPU, for a
# resident size that stays at its peak. No effect with another allocator. false: glibc's defaults.
keep_freed_memory: true
# The longest per-pixel chains on the CPU (L_N's mean-cross normals, the renderer's noise): auto = numba kernels where
# numba imports (pip install -e ".[kernels]"), torch's / numpy's operators otherwise and on a GPU; torch; numba (an
# error without it). selfsup_geo/kernels, docs/losses.md, docs/data.md.
kernels: auto
checkpoint_every_n_steps: 100
# A run resumed in the middle of an epoch continues that epoch's data order where it stopped (the training
# DataLoader becomes a ResumableDataLoader), and the torch/numpy/python RNG states travel in checkpoints.
resumable_data: true
save_rng_state: true
# A non-finite loss or gradient: `skip` leaves weights, optimiser state and BatchNorm statistics as they were and
# counts the step (train/nonfinite_skipped), stopping after `max_consecutive_skips` in a row; `stop` saves
# checkpoints/nonfinite-step<N>.ckpt and ends the run with a message naming the loss term; `off` checks nothing.
nonfinite:
  action: skip
  max_consecutive_skips: 20

# In a multirun a failed job leaves <job dir>/failed.txt and returns NaN, and the others go on; at the end,
# <sweep dir>/sweep_summary.yaml lists each job's optimized_metric or its failure.
hydra:
  callbacks:
    sweep_summary:
      _target_: selfsup_geo.lightning.reliability.SweepSummary
