"""The three nets of the paper: DepthNet, NormalNet (encoder-decoder) and PoseNet.

Encoders (``resnet50_1by2``, ``resnet18_small``) and decoders (``bilinear``, ``skip_conv``) are chosen by
name, so Hydra can instantiate the nets from plain config values. See ``docs/models.md``.
"""

from selfsup_geo.models.decoder import DECODERS, BilinearDecoder, SkipConvDecoder, build_decoder
from selfsup_geo.models.depth_normal import DepthNet, NormalNet
from selfsup_geo.models.pose import PoseNet
from selfsup_geo.models.resnet import ENCODERS, BasicBlock, Bottleneck, ResNetEncoder, build_encoder

__all__ = [
    "DECODERS",
    "ENCODERS",
    "BasicBlock",
    "BilinearDecoder",
    "Bottleneck",
    "DepthNet",
    "NormalNet",
    "PoseNet",
    "ResNetEncoder",
    "SkipConvDecoder",
    "build_decoder",
    "build_encoder",
]
