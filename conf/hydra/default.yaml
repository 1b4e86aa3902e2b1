# @package hydra
run:
  dir: ${paths.log_dir}/${task_name}/runs/${now:%Y-%m-%d}_${now:%H-%M-%S}
sweep:
  dir: ${paths.log_dir}/${task_name}/multiruns/${now:%Y-%m-%d}_${now:%H-%M-%S}
  subdir: ${hydra.job.num}_${hydra.job.override_dirname}
job:
  chdir: false
  config:
    override_dirname:
      exclude_keys: [ckpt_path, seed]
