# Where runs go. Override root_dir (or hydra.run.dir) to put them elsewhere.
root_dir: ${oc.env:SELFSUP_GEO_ROOT,.}
log_dir: ${paths.root_dir}/outputs
output_dir: ${hydra:runtime.output_dir}
