"""KITTI: readers of the raw data, stereo 2015 and odometry formats, depth ground truth, the raw-data dataset and
datamodule, and a KITTI-format fixture writer (``selfsup_geo.data.kitti.fixture``). See docs/kitti.md."""

from .calib import (
    KittiCalibration,
    OdometryCalibration,
    load_raw_calibration,
    load_stereo2015_calibration,
    read_calib_file,
    read_odometry_calib,
)
from .datamodule import KittiDataModule
from .depth import ProjectedPoints, depth_map_from_points, generate_depth_map, project_velodyne
from .errors import KittiFormatError
from .fixture import FixtureInfo, write_kitti_fixture
from .io import (
    SplitEntry,
    Stereo2015Paths,
    load_velodyne_points,
    odometry_calib_path,
    odometry_image_path,
    odometry_poses_path,
    raw_image_path,
    read_disparity_png,
    read_image,
    read_odometry_poses,
    read_split_file,
    read_train_mapping,
    stereo2015_paths,
    velodyne_path,
)
from .raw import KittiRawDataset, collate_skip_bad

__all__ = [
    "FixtureInfo",
    "KittiCalibration",
    "KittiDataModule",
    "KittiFormatError",
    "KittiRawDataset",
    "OdometryCalibration",
    "ProjectedPoints",
    "SplitEntry",
    "Stereo2015Paths",
    "collate_skip_bad",
    "depth_map_from_points",
    "generate_depth_map",
    "load_raw_calibration",
    "load_stereo2015_calibration",
    "load_velodyne_points",
    "odometry_calib_path",
    "odometry_image_path",
    "odometry_poses_path",
    "project_velodyne",
    "raw_image_path",
    "read_calib_file",
    "read_disparity_png",
    "read_image",
    "read_odometry_calib",
    "read_odometry_poses",
    "read_split_file",
    "read_train_mapping",
    "stereo2015_paths",
    "velodyne_path",
    "write_kitti_fixture",
]
