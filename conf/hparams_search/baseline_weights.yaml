# @package _global_
# The same search for the baseline (Stereo + Inv. Depth Smoothness): its one prior weight, with the same number of
# trials as hparams_search=full_weights, so that both sides of the comparison are tuned alike.
#   python -m selfsup_geo.train experiment=research_cpu hparams_search=baseline_weights
# writes <sweep dir>/configs/loss/tuned_baseline.yaml.
defaults:
  - override /loss: baseline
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
    study_name: baseline_weights
    n_jobs: 1
    direction: minimize
    n_trials: 16
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: 1234
      n_startup_trials: 6
    params:
      loss.terms.inv_depth_smoothness.weight: tag(log, interval(0.05, 50.0))
  callbacks:
    tuned_loss:
      _target_: selfsup_geo.hparams_search.TunedLossConfig
      name: tuned_baseline
