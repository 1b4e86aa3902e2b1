# @package _global_
# The paper's weight search for the full model (Stereo + Normal + Temporal): Optuna's TPE over the five prior
# weights (L_P's stays 1: it sets the scale), each trial a training run of the chosen budget, scored on the
# validation split. At the end <sweep dir>/configs/loss/tuned_full.yaml holds the best weights:
#   pip install -e ".[sweep]"
#   python -m selfsup_geo.train experiment=research_cpu hparams_search=full_weights
#   python -m selfsup_geo.train experiment=research_cpu -cd <sweep dir>/configs loss=tuned_full
# The ranges span the paper's weights [1, 13, 1, 0.7, 1, 0.01] by a factor of about 30 either way; L_DN's reaches
# down to 0.05 (at 64x208 the best smoothness weight was near 0.5, docs/benchmarks.md) and shares its range with
# the baseline's smoothness weight. The search also chooses whether L_N's target is detached from the depth (with
# L_N pulling the depth, depth did not learn in one-batch overfits at any L_DN weight tried).
# Compare with the baseline only at the same budget: hparams_search=baseline_weights, same n_trials.
defaults:
  - override /loss: full
  - override /hydra/sweeper: optuna

optimized_metric: val/abs_rel
validate_untrained: false
test: false

hydra:
  mode: MULTIRUN
  sweep:
    subdir: trial_${hydra.job.num}   # the trial's weights are in its .hydra/overrides.yaml
  sweeper:
    _target_: hydra_plugins.hydra_optuna_sweeper.optuna_sweeper.OptunaSweeper
    storage: null
    study_name: full_weights
    n_jobs: 1
    direction: minimize
    n_trials: 16
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: 1234
      n_startup_trials: 6
    params:
      loss.terms.depth_normal.weight: tag(log, interval(0.05, 50.0))
      loss.terms.normal_direction.detach_target: choice(true, false)
      loss.terms.normal_direction.weight: tag(log, interval(0.03, 30.0))
      loss.terms.normal_smoothness.weight: tag(log, interval(0.02, 20.0))
      loss.terms.depth_temporal.weight: tag(log, interval(0.03, 30.0))
      loss.terms.normal_temporal.weight: tag(log, interval(0.0003, 0.3))
  callbacks:
    tuned_loss:
      _target_: selfsup_geo.hparams_search.TunedLossConfig
      name: tuned_full
