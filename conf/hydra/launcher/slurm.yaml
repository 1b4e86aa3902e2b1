# @package hydra.launcher
# Hydra's submitit launcher on SLURM (pip install -e ".[cluster]"): every job of a multirun becomes a SLURM job.
#   python -m selfsup_geo.train -m hydra/launcher=slurm hydra.launcher.partition=<partition> \
#       hydra.sweep.dir=outputs/sweeps/<name> ckpt_path=last loss=full,baseline seed=0,1,2
# One GPU per job by default; for DDP inside a job set tasks_per_node = gpus_per_node = trainer.devices
# (Lightning reads SLURM's environment; docs/training.md, "Sweeps on a cluster"). Any field of the plugin's
# SlurmQueueConf can be overridden: hydra.launcher.<field>=...
defaults:
  - submitit_slurm
  - _self_

submitit_folder: ${hydra.sweep.dir}/.submitit/%j   # submitit's pickles and each job's stdout/stderr
timeout_min: 720
nodes: 1
tasks_per_node: 1
gpus_per_node: 1
cpus_per_task: 10
mem_gb: 64
partition: null
account: null
qos: null
constraint: null
comment: null
array_parallelism: 64   # jobs of the sweep running at once
max_num_timeout: 3      # requeue a job preempted or out of time this often; with ckpt_path=last it resumes from last.ckpt
setup: []               # shell lines run before each job (module load ..., source venv/bin/activate)
additional_parameters: {}
