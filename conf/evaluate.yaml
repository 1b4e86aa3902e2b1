# python -m selfsup_geo.evaluate task=depth|normal|pose ckpt_path=/path/to/last.ckpt data.root=/path/to/kitti_raw
# The paper's protocols (docs/evaluation.md): depth = Table I (Eigen test), normal = Table II (KITTI stereo 2015),
# pose = KITTI odometry 09 and 10. Results: a table on the terminal, metrics.json and metrics.csv in the run
# directory (outputs/evaluate/runs/<date>_<time>/ unless hydra.run.dir says otherwise).
defaults:
  - paths: default
  - hydra: default
  - _self_

task_name: evaluate
task: depth              # depth | normal | pose
ckpt_path: ???           # a .ckpt written by python -m selfsup_geo.train
device: auto             # auto (cuda when available) | cpu | cuda | cuda:1 ...
height: null             # network input size; null = the checkpoint's data.height / data.width
width: null
batch_size: 4
num_workers: 0           # DataLoader workers for the depth task
progress: true           # rich progress bars
keep_freed_memory: true  # glibc keeps freed memory for the next batch (as training; selfsup_geo/allocator.py)
kernels: auto            # numba CPU kernels where numba imports, else torch (as training; selfsup_geo/kernels)
median_scaling: false    # depth: per-image median scaling (off for the paper: stereo training gives metric depth)

data:
  root: ???                                            # KITTI raw: 2011_09_26/ ... (calibration + drives)
  split: ${data.root}/splits/eigen/test_files.txt      # depth: the Eigen test split (697 lines)
  gt_depths: null                                      # depth: npz from export_gt; null = velodyne on the fly
  stereo2015_root: ${data.root}/kitti_stereo_2015      # normal: holds training/ and devkit/
  train_split: ${data.root}/splits/eigen_zhou/train_files.txt   # normal: images mapped to these frames are dropped
  odometry_root: ${data.root}/odometry                 # pose: holds sequences/XX/ and poses/XX.txt

depth:
  min_depth: 1.0e-3
  max_depth: 80.0
  crop: garg             # garg | eigen | none
  median_scaling: ${median_scaling}

normal:
  crop: garg
  match: frame           # frame: drop images mapped to a training frame | drive: to any frame of a training drive
  average: pixels        # pixels: pool all scored pixels | images: average per-image metrics
  inpaint_solver: mixed_precision   # mixed_precision (PARDISO if mkl is installed, else SuperLU) | mixed_precision_pardiso
                                    # | mixed_precision_superlu | nested_dissection | spsolve (same answer to 1e-6 m, slower)
  gt_cache: null         # a folder to keep the inpainted GT normals in (re-used by later runs)
  max_images: null       # score only the first N kept images (quick checks)

pose:
  sequences: [9, 10]
  snippet_length: 5

# -m task=depth,normal,pose: one folder per task (<sweep dir>/<job number>_<task>), paths kept out of the name.
hydra:
  sweep:
    subdir: ${hydra.job.num}_${task}
