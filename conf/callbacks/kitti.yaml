# KITTI training: the default callbacks, plus the paper's protocols on held-out data (docs/evaluation.md):
#   eigen_depth         Eigen protocol (full-size velodyne GT, Garg crop, 80 m, metric) on the validation split,
#                       every validation -> val/eigen_abs_rel ... val/eigen_a3; the best checkpoint follows it.
#   stereo2015_normals  normal protocol on KITTI stereo 2015 (images not in the training split), every 5th
#                       validation -> val/s2015_normalnet_mean ..., val/s2015_from_depth_mean ...; optional: when
#                       the folder is absent it is switched off with a warning (callbacks.stereo2015_normals=null).
# Both build their dataset at setup (_recursive_: false) from the data config.
defaults:
  - default

model_checkpoint:
  monitor: val/eigen_abs_rel
learning_curves:
  metrics: [val/eigen_abs_rel, val/s2015_normalnet_mean, val/s2015_from_depth_mean]

eigen_depth:
  _target_: selfsup_geo.lightning.DepthProtocolCallback
  _recursive_: false
  dataset:
    _target_: selfsup_geo.eval.KittiDepthEvalDataset
    root: ${data.root}
    split: ${data.val_split}
    split_dir: ${data.split_dir}
    height: ${data.height}
    width: ${data.width}
  every_n_validations: 1
  max_images: 200          # spread evenly over the split (eigen_zhou val has 4424 frames); null = all
  batch_size: ${data.batch_size}
  crop: garg
  max_depth: 80.0
  median_scaling: false

stereo2015_normals:
  _target_: selfsup_geo.lightning.NormalProtocolCallback
  _recursive_: false
  required: false
  prefix: s2015_
  dataset:
    _target_: selfsup_geo.eval.Stereo2015NormalDataset
    root: ${data.root}/kitti_stereo_2015
    train_split: ${data.train_split}
    split_dir: ${data.split_dir}
    raw_root: ${data.root}
    height: ${data.height}
    width: ${data.width}
    cache_dir: ${paths.output_dir}/normal_gt_cache   # the inpainted GT (slow: ~2.5 s per image) is kept here
  every_n_validations: 5
  max_images: 30
