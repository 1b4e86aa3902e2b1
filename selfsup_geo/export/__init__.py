"""Export the nets for deployment: ``python -m selfsup_geo.export ckpt_path=... format=onnx|torchscript``.

Each net becomes one file with dynamic batch, height and width (any size the encoder accepts):

- ``depth_net``: ``image`` (B, 3, H, W) float32 RGB in [0, 1] -> ``inv_depth`` (B, 1, H, W), the finest scale
  (depth in metres = 1 / (inv_depth + 1e-4));
- ``normal_net``: ``image`` -> ``normals`` (B, 3, H, W), unit, camera frame (x right, y down, z forward);
- ``pose_net``: ``image_t``, ``image_prev`` -> ``T_t_to_prev`` (B, 4, 4) and ``pose_vec`` (B, 6) = [t, omega].

After every export the file is loaded back (onnxruntime, or ``torch.jit.load``) and run on random inputs at
two resolutions; the export fails when any output differs from PyTorch by more than ``parity.tolerance``.
``manifest_<format>.json`` beside the files records the inputs, outputs and the measured differences.

ONNX uses torch's dynamo exporter (``torch.export`` + onnxscript): the TorchScript-based exporter is
deprecated in torch 2.13. TorchScript files come from ``torch.jit.trace``; the nets' Python-level input
checks are frozen in the trace, while sizes taken from tensors (the decoder's upsampling targets) stay
dynamic.

Modules: :mod:`.nets` (what is exported), :mod:`.formats` (ONNX, TorchScript), :mod:`.parity` (the check against
PyTorch), :mod:`.cli` (the command, ``main``).
"""

# Names outside __all__ (as before the split) are re-exported explicitly, "x as x".
from .cli import default_output as default_output
from .cli import export
from .cli import main as main
from .errors import ExportError
from .formats import EXPORTERS as EXPORTERS
from .formats import FORMATS
from .formats import Runner as Runner
from .formats import export_onnx as export_onnx
from .formats import export_torchscript as export_torchscript
from .nets import NETS, FinestScale, NetSpec, deployable_nets
from .nets import Pose as Pose
from .nets import random_inputs as random_inputs
from .parity import export_net, parity_check

__all__ = [
    "FORMATS",
    "NETS",
    "ExportError",
    "FinestScale",
    "NetSpec",
    "deployable_nets",
    "export",
    "export_net",
    "parity_check",
]
