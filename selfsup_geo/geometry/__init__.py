"""Camera geometry on kornia: poses, back-projection, projection, warping and normals.

Conventions (DESIGN.md): camera x right, y down, z forward; pixel centres at integers; poses ``T_a_to_b`` map
camera-a coordinates to camera b; the stereo transform is ``T_left_to_right`` = translation (-baseline, 0, 0);
normals are unit and face the camera.
"""

from .camera import backproject, crop_intrinsics, pixel_rays, project, resize_intrinsics, scale_intrinsics
from .depth import INV_DEPTH_EPS, inv_depth_to_depth
from .normals import normals_from_depth, orient_to_camera, rotate_normals
from .pose import invert_pose, pose_vec_to_mat, stereo_transform, transform_points_map
from .warp import inverse_warp, project_to_source, sample

__all__ = [
    "INV_DEPTH_EPS",
    "backproject",
    "crop_intrinsics",
    "inv_depth_to_depth",
    "inverse_warp",
    "invert_pose",
    "normals_from_depth",
    "orient_to_camera",
    "pixel_rays",
    "pose_vec_to_mat",
    "project",
    "project_to_source",
    "resize_intrinsics",
    "rotate_normals",
    "sample",
    "scale_intrinsics",
    "stereo_transform",
    "transform_points_map",
]
