"""Evaluation: the metrics of the paper's Tables I (depth) and II (normals), the protocols that produce them
(Eigen depth, stereo 2015 normals, odometry), and the inpainting the normal ground truth needs. See
docs/evaluation.md."""

from .datasets import KittiDepthEvalDataset, Stereo2015NormalDataset, ground_truth_of
from .depth_protocol import (
    DepthEvaluator,
    crop_mask,
    eigen_crop_mask,
    evaluate_depth,
    garg_crop_mask,
    resize_depth,
)
from .inpaint import INPAINT_SOLVERS, fill_depth_colorization
from .metrics import (
    DEPTH_METRICS,
    NORMAL_METRICS,
    angular_error_deg,
    compute_depth_metrics,
    compute_normal_metrics,
)
from .normal_protocol import (
    NormalEvaluator,
    disparity_to_depth,
    normal_ground_truth,
    select_normal_eval_images,
    stereo2015_calibration,
)
from .pose_metrics import (
    absolute_from_relative,
    compute_ate,
    evaluate_pose_sequence,
    kitti_odometry_errors,
    relative_from_absolute,
    snippet_ate,
)

__all__ = [
    "DEPTH_METRICS",
    "INPAINT_SOLVERS",
    "NORMAL_METRICS",
    "DepthEvaluator",
    "KittiDepthEvalDataset",
    "NormalEvaluator",
    "Stereo2015NormalDataset",
    "absolute_from_relative",
    "angular_error_deg",
    "compute_ate",
    "compute_depth_metrics",
    "compute_normal_metrics",
    "crop_mask",
    "disparity_to_depth",
    "eigen_crop_mask",
    "evaluate_depth",
    "evaluate_pose_sequence",
    "fill_depth_colorization",
    "garg_crop_mask",
    "ground_truth_of",
    "kitti_odometry_errors",
    "normal_ground_truth",
    "relative_from_absolute",
    "resize_depth",
    "select_normal_eval_images",
    "snippet_ate",
    "stereo2015_calibration",
]
