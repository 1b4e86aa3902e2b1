"""The two decoders the paper compares (section "Network Architecture").

Both take the encoder's feature pyramid (strides 2, 4, 8, 16, 32) and return *logits* (no activation) at the
requested scales; scale ``s`` is stride ``2**s`` (0 = the input resolution). The heads (sigmoid, L2
normalisation) live in the nets. Upsampling targets the skip's exact size, so any input size works.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from selfsup_geo.models.common import cat_channels, conv_bn_relu, unknown_name_error

MAX_SCALE = 3  # predictions at strides 1, 2, 4, 8


def check_scales(scales: Sequence[int]) -> tuple[int, ...]:
    """Validate and return ``scales`` as a tuple of ints in [0, MAX_SCALE], no duplicates."""
    scales = tuple(int(s) for s in scales)
    if not scales or len(set(scales)) != len(scales) or not all(0 <= s <= MAX_SCALE for s in scales):
        raise ValueError(f"scales must be distinct ints in 0..{MAX_SCALE} (stride 2**s), got {scales}")
    return scales


def _up(x: torch.Tensor, size: Sequence[int]) -> torch.Tensor:
    return F.interpolate(x, size=tuple(size), mode="bilinear", align_corners=False)


class BilinearDecoder(nn.Module):
    """The "simple bilinear upsampler" of Garg et al. 2016 / Depth-VO-Feat (FCN-style score fusion).

    A 1x1 conv scores every pyramid level; starting from the coarsest score, the running prediction is
    bilinearly upsampled x2 and the next finer level's score is added, down to stride 2, then bilinearly
    upsampled to the input size. There are no convolutions on upsampled maps, hence the blurrier output
    the paper reports. The finer scores start at zero, so at initialisation the output is the plain bilinear
    upsampling of the coarsest prediction (Depth-VO-Feat gets the same effect by scaling the skip features
    by 1e-2 ... 1e-6).

    Args:
        encoder_channels: channels of the 5 encoder features, strides 2..32 (``encoder.out_channels``).
        out_channels: prediction channels (1 for inverse depth, 3 for normals).
        scales: which strides ``2**s`` to return, in this order.

    Shapes:
        features: list of 5 (B, C_i, H_i, W_i); output_size (H, W) -> list of (B, out_channels, H_s, W_s).
    """

    def __init__(
        self, encoder_channels: Sequence[int], out_channels: int, scales: Sequence[int] = (0,)
    ) -> None:
        super().__init__()
        self.scales = check_scales(scales)
        self.score = nn.ModuleList(nn.Conv2d(int(c), out_channels, 1) for c in encoder_channels)
        for conv in self.score[:-1]:
            nn.init.zeros_(conv.weight)
            nn.init.zeros_(conv.bias)

    @property
    def output_convs(self) -> list[nn.Conv2d]:
        """Convs whose bias shifts every output logit (only the coarsest score carries a bias at init)."""
        return [self.score[-1]]

    def forward(self, features: Sequence[torch.Tensor], output_size: Sequence[int]) -> list[torch.Tensor]:
        x = self.score[-1](features[-1])
        out = {}
        for i in range(len(features) - 2, -1, -1):  # strides 16, 8, 4, 2 -> scales 4, 3, 2, 1
            f = features[i]
            x = _up(x, f.shape[-2:]) + self.score[i](f)
            out[i + 1] = x
        out[0] = _up(x, output_size)
        return [out[s] for s in self.scales]


class SkipConvDecoder(nn.Module):
    """Bilinear upsampling with convolutions (the paper's sharper decoder, better for normals).

    Per level, coarse to fine: bilinear x2 -> concatenate the encoder feature of that stride (skip
    connection) -> two conv3x3 + BatchNorm + ReLU. After the stride-2 level one more upsampling to the input
    size and two convs (no skip there). A conv3x3 prediction head sits at every requested scale.

    Args:
        encoder_channels: channels of the 5 encoder features, strides 2..32.
        out_channels: prediction channels.
        scales: which strides ``2**s`` to return, in this order.
        channels: decoder widths at strides 16, 8, 4, 2, 1 (coarse to fine). Default: half the encoder
            width at the same stride, and a quarter of the stem width at stride 1 (at least 16); for
            ResNet50-1by2 that is (256, 128, 64, 32, 16).

    Shapes:
        features: list of 5 (B, C_i, H_i, W_i); output_size (H, W) -> list of (B, out_channels, H_s, W_s).
    """

    def __init__(
        self,
        encoder_channels: Sequence[int],
        out_channels: int,
        scales: Sequence[int] = (0,),
        channels: Sequence[int] | None = None,
    ) -> None:
        super().__init__()
        self.scales = check_scales(scales)
        enc = [int(c) for c in encoder_channels]
        if len(enc) != 5:
            raise ValueError(f"expected 5 encoder feature channels (strides 2..32), got {enc}")
        if channels is None:
            channels = [max(c // 2, 16) for c in enc[3::-1]] + [max(enc[0] // 4, 16)]
        channels = [int(c) for c in channels]
        if len(channels) != 5:
            raise ValueError(f"decoder channels need 5 entries (strides 16, 8, 4, 2, 1), got {channels}")
        skips = enc[3::-1] + [0]  # skip widths at strides 16, 8, 4, 2; none at full resolution
        n_levels = 5 - min(self.scales)  # levels finer than the finest requested scale are not built
        blocks, prev = [], enc[4]
        for c, skip in list(zip(channels, skips))[:n_levels]:
            blocks.append(nn.Sequential(conv_bn_relu(prev + skip, c), conv_bn_relu(c, c)))
            prev = c
        self.blocks = nn.ModuleList(blocks)
        # Level k (0..4) is stride 2**(4-k), i.e. scale 4-k.
        self.heads = nn.ModuleDict(
            {str(s): nn.Conv2d(channels[4 - s], out_channels, 3, padding=1) for s in self.scales}
        )
        for m in self.blocks.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    @property
    def output_convs(self) -> list[nn.Conv2d]:
        """The prediction heads, one per requested scale."""
        return list(self.heads.values())

    def forward(self, features: Sequence[torch.Tensor], output_size: Sequence[int]) -> list[torch.Tensor]:
        x = features[-1]
        out = {}
        for k, block in enumerate(self.blocks):
            scale = 4 - k
            if scale > 0:
                skip = features[scale - 1]
                x = block(cat_channels([_up(x, skip.shape[-2:]), skip]))
            else:
                x = block(_up(x, output_size))
            if str(scale) in self.heads:
                out[scale] = self.heads[str(scale)](x)
        return [out[s] for s in self.scales]


DECODERS = {"bilinear": BilinearDecoder, "skip_conv": SkipConvDecoder}


def build_decoder(
    name: str,
    encoder_channels: Sequence[int],
    out_channels: int,
    scales: Sequence[int] = (0,),
    channels: Sequence[int] | None = None,
) -> nn.Module:
    """Build a decoder by name (``"bilinear"`` or ``"skip_conv"``); ``channels`` only applies to skip_conv."""
    if name not in DECODERS:
        raise unknown_name_error("decoder", name, DECODERS)
    if name == "bilinear":
        if channels is not None:
            raise ValueError("decoder_channels only applies to the 'skip_conv' decoder; 'bilinear' has none")
        return BilinearDecoder(encoder_channels, out_channels, scales)
    return SkipConvDecoder(encoder_channels, out_channels, scales, channels)
