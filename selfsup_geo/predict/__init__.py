"""Depth and normals for your own pictures: ``python -m selfsup_geo.predict ckpt_path=.. input=.. output=..``

``input`` is an image, a folder of images or a video. For every frame, into ``output``:

- ``<name>_depth.npy``: metric depth in metres, float32 (H, W), at the input's size;
- ``<name>_normals.npy``: unit normals, float32 (H, W, 3), camera frame (x right, y down, z forward);
- ``<name>_depth.png``: depth coloured by inverse depth, with a colour bar in metres;
- ``<name>_normals.png``: normals as RGB (mapping in :mod:`selfsup_geo.visualize`);
- ``<name>.ply`` (``save.ply=true``): the coloured point cloud ``X = D(p) K^-1 p`` at the input's size;

and ``predictions.json`` (per frame: source, sizes, intrinsics at the input's and the net's size; skipped
files and why) plus ``predict_config.yaml``. Images are named by their file name, video frames by their index.

The nets run at the checkpoint's training size (``height``/``width`` override it): the image is resized with
OpenCV (area when shrinking, bilinear otherwise; both half-pixel-centred, as
:func:`~selfsup_geo.geometry.resize_intrinsics` assumes), and the inverse depth is upsampled back bilinearly
before ``D = 1 / (D_inv + 1e-4)``, so the depth is never interpolated across a depth edge in metres.

Modules: :mod:`.inputs` (images, folders, videos), :mod:`.intrinsics`, :mod:`.predictor` (the nets at any size),
:mod:`.pointcloud`, :mod:`.writers` (one frame's files), :mod:`.cli` (the command, ``main``).
"""

# Names outside __all__ (as before the split) are re-exported explicitly, "x as x".
from .cli import main as main
from .cli import predict
from .errors import PredictError
from .inputs import IMAGE_EXTENSIONS as IMAGE_EXTENSIONS
from .inputs import VIDEO_EXTENSIONS as VIDEO_EXTENSIONS
from .inputs import Frame, list_frames, read_image
from .intrinsics import default_intrinsics as default_intrinsics
from .intrinsics import load_intrinsics
from .pointcloud import point_cloud
from .predictor import Prediction, Predictor, resize_image
from .predictor import net_size as net_size
from .predictor import pick_device as pick_device
from .writers import save_frame as save_frame

__all__ = [
    "Frame",
    "PredictError",
    "Prediction",
    "Predictor",
    "list_frames",
    "load_intrinsics",
    "point_cloud",
    "predict",
    "read_image",
    "resize_image",
]
