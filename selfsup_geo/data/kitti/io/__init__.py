"""KITTI file readers and path layouts: images, velodyne scans, disparity PNGs, split files, odometry poses.

Every malformed or missing file raises ``KittiFormatError`` naming the path (and line) and what was expected.
One module per format: :mod:`.images`, :mod:`.raw_layout` (raw-data paths, velodyne scans), :mod:`.splits`,
:mod:`.stereo2015`, :mod:`.odometry`; every name is importable from here.
"""

from .images import image_size, read_disparity_png, read_image, resize_image, write_disparity_png, write_image
from .odometry import (
    odometry_calib_path,
    odometry_image_path,
    odometry_poses_path,
    read_odometry_poses,
    write_odometry_poses,
)
from .raw_layout import load_velodyne_points, raw_image_path, velodyne_path, write_velodyne_points
from .splits import SplitEntry, read_split_file, read_split_lines, write_split_file
from .stereo2015 import Stereo2015Paths, read_train_mapping, stereo2015_paths

__all__ = [
    "SplitEntry",
    "Stereo2015Paths",
    "image_size",
    "load_velodyne_points",
    "odometry_calib_path",
    "odometry_image_path",
    "odometry_poses_path",
    "raw_image_path",
    "read_disparity_png",
    "read_image",
    "read_odometry_poses",
    "read_split_file",
    "read_split_lines",
    "read_train_mapping",
    "resize_image",
    "stereo2015_paths",
    "velodyne_path",
    "write_disparity_png",
    "write_image",
    "write_odometry_poses",
    "write_split_file",
    "write_velodyne_points",
]
