# KITTI raw, monodepth2's Eigen splits (docs/kitti.md): train on eigen_zhou, validate on its val split with velodyne
# depth, test on the Eigen test split (697 images). Set the root: `data=kitti_eigen data.root=/path/to/kitti_raw`.
_target_: selfsup_geo.data.kitti.KittiDataModule
root: ???                # holds 2011_09_26/ ... (calibration + drives) and, by default, splits/
split_dir: null          # null: ${data.root}/splits (copy monodepth2's splits/ folder there), or any folder
train_split: eigen_zhou/train_files.txt   # relative to split_dir unless absolute
val_split: eigen_zhou/val_files.txt
test_split: eigen/test_files.txt          # null: test on the validation split
height: 160              # the paper's input size (Depth-VO-Feat): 160x608
width: 608
batch_size: 8
num_workers: 4           # > 0 uses persistent workers
augment: true            # photometric jitter on the training split, one colour map per sample
flip: true               # mirror half the training samples (T_stereo sign and cx follow)
on_bad_file: error       # error | skip: a missing/corrupt file stops with its path, or is logged and counted
seed: 0                  # shuffling order of the training split
pin_memory: null         # null: pin when CUDA is available
prev_stereo: false       # the other camera at t-1 (image_prev_stereo): read by no term of the paper; true to load it
# The velodyne depth of the training frames (depth_gt): read in training only by the supervised depth term (a bound);
# auto: loaded when the model's loss reads it, otherwise not decoded. true / false: always / never.
train_ground_truth: auto
