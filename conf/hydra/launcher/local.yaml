# @package hydra.launcher
# The SLURM launcher's local twin: the same submitit path (the job pickled, run in its own process, its stdout in
# <sweep dir>/.submitit/<job id>/), on this machine; to try a cluster sweep before submitting it.
#   python -m selfsup_geo.train -m hydra/launcher=local loss=full,baseline debug=fast_dev_run
defaults:
  - submitit_local
  - _self_

submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 720
nodes: 1
tasks_per_node: 1
gpus_per_node: 0
cpus_per_task: 1
