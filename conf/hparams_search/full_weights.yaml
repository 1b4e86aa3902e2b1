# @package _global_
# The paper's weight search for the full model (Stereo + Normal + Temporal): Optuna's TPE over the five prior
# weights (L_P's stays 1: it sets the scale), each trial a training run of the chosen budget, scored on the
# validation split. At the end <sweep dir>/configs/loss/tuned_full.yaml holds the best weights:
#   pip install -e ".[sweep]"
#   python -m selfsup_geo.train experiment=research_cpu hparams_search=full_weights
#   python -m selfsup_geo.train experiment=research_cpu -cd <sweep dir>/configs loss=tuned_full
# The ranges span the paper's weights [1, 13, 1, 0.7, 1, 0.01] by a factor of about 30 either way.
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
      loss.terms.depth_normal.weight: tag(log, interval(0.4, 400.0))
      loss.terms.normal_direction.weight: tag(log, interval(0.03, 30.0))
      loss.terms.normal_smoothness.weight: tag(log, interval(0.02, 20.0))
      loss.terms.depth_temporal.weight: tag(log, interval(0.03, 30.0))
      loss.terms.normal_temporal.weight: tag(log, interval(0.0003, 0.3))
  callbacks:
    tuned_loss:
      _target_: selfsup_geo.hparams_search.TunedLossConfig
      name: tuned_full
