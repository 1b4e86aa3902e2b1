"""DepthNet and NormalNet: one encoder-decoder architecture, two output heads.

Paper, "Network Architecture": "For both the depth CNN and normal CNN, we use the same architecture except
for the last prediction layer, which has a 1-channel output for the depth CNN while a 3-channel output for
the normal CNN."
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn

from selfsup_geo.models.common import check_image, normalize_image
from selfsup_geo.models.decoder import build_decoder, check_scales
from selfsup_geo.models.resnet import build_encoder

Prediction = torch.Tensor | list[torch.Tensor]


class _EncoderDecoder(nn.Module):
    """Image in [0, 1] -> encoder -> decoder logits -> ``_activate`` per scale."""

    out_channels: int

    def __init__(
        self,
        encoder: str,
        decoder: str,
        scales: Sequence[int],
        width_mult: float,
        decoder_channels: Sequence[int] | None,
    ) -> None:
        super().__init__()
        self.scales = check_scales(scales)
        self.encoder = build_encoder(encoder, width_mult)
        self.decoder = build_decoder(
            decoder, self.encoder.out_channels, self.out_channels, self.scales, decoder_channels
        )

    def _activate(self, logits: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def forward(self, image: torch.Tensor) -> Prediction:
        check_image(image)
        features = self.encoder(normalize_image(image))
        outputs = [self._activate(x) for x in self.decoder(features, image.shape[-2:])]
        return outputs[0] if len(outputs) == 1 else outputs


class DepthNet(_EncoderDecoder):
    """Single-view inverse depth.

    Args:
        encoder: ``"resnet50_1by2"`` (paper) or ``"resnet18_small"`` (CPU).
        decoder: ``"skip_conv"`` (paper's sharper decoder) or ``"bilinear"`` (Garg / Depth-VO-Feat).
        scales: strides ``2**s`` to predict at; ``(0,)`` is the input resolution only.
        width_mult: scales every encoder width.
        decoder_channels: skip_conv widths at strides 16, 8, 4, 2, 1 (None: derived from the encoder).
        max_inv_depth, min_inv_depth: the sigmoid is mapped to [min_inv_depth, max_inv_depth] (1/m), so
            depth >= 1 / max_inv_depth; with the default 1.0 the nearest representable depth is 1 m.
        init_inv_depth: inverse depth the untrained net predicts (output bias); None keeps the sigmoid's 0.5.

    Shapes:
        image (B, 3, H, W) in [0, 1] -> inverse depth (B, 1, H, W); with several scales a list, in the order
        of ``scales``, of (B, 1, ceil(H / 2**s), ceil(W / 2**s)).

    Example:
        >>> net = DepthNet("resnet18_small").eval()
        >>> net(torch.rand(2, 3, 64, 96)).shape
        torch.Size([2, 1, 64, 96])
    """

    out_channels = 1

    def __init__(
        self,
        encoder: str = "resnet50_1by2",
        decoder: str = "skip_conv",
        scales: Sequence[int] = (0,),
        width_mult: float = 1.0,
        decoder_channels: Sequence[int] | None = None,
        max_inv_depth: float = 1.0,
        min_inv_depth: float = 0.0,
        init_inv_depth: float | None = None,
    ) -> None:
        if not 0.0 <= min_inv_depth < max_inv_depth:
            raise ValueError(
                f"need 0 <= min_inv_depth < max_inv_depth, got min={min_inv_depth}, max={max_inv_depth}"
            )
        if init_inv_depth is not None and not min_inv_depth < init_inv_depth < max_inv_depth:
            raise ValueError(f"init_inv_depth must lie strictly between min_inv_depth={min_inv_depth} and "
                             f"max_inv_depth={max_inv_depth}, got {init_inv_depth}")
        super().__init__(encoder, decoder, scales, width_mult, decoder_channels)
        self.max_inv_depth = float(max_inv_depth)
        self.min_inv_depth = float(min_inv_depth)
        if init_inv_depth is not None:
            # Start far rather than at the middle of the range: a photometric loss only sees a few pixels
            # around the current match, and the middle of [0, 1] 1/m is 2 m, tens of pixels of disparity off.
            fraction = (init_inv_depth - self.min_inv_depth) / (self.max_inv_depth - self.min_inv_depth)
            with torch.no_grad():
                for conv in self.decoder.output_convs:
                    conv.bias.fill_(math.log(fraction / (1.0 - fraction)))

    def _activate(self, logits: torch.Tensor) -> torch.Tensor:
        # Paper: "We use sigmoid activation at the end of the depth and normal network."
        return self.min_inv_depth + (self.max_inv_depth - self.min_inv_depth) * torch.sigmoid(logits)


class NormalNet(_EncoderDecoder):
    """Single-view surface normals, unit length, in the camera frame.

    Same arguments as :class:`DepthNet` (no depth range), plus ``eps`` of the L2 normalisation.

    Paper: "We use sigmoid activation at the end of the depth and normal network. We additionally apply a
    L2-normalization on the surface normals to get unit normals." A sigmoid lives in [0, 1]^3, which cannot
    express the camera-facing normals of this project (<N, X> < 0, e.g. (0, 0, -1) for a fronto-parallel
    plane: z is always negative). So the sigmoid is mapped to [-1, 1]^3 by ``2 * s - 1`` before the L2
    normalisation. The z logit starts with a negative bias so the initial normals point roughly at the
    camera, away from the degenerate zero vector that 2 * sigmoid(0) - 1 would give everywhere.

    Shapes:
        image (B, 3, H, W) in [0, 1] -> normals (B, 3, H, W) with unit norm over dim 1; with several scales
        a list, in the order of ``scales``.
    """

    out_channels = 3
    # 2 * sigmoid(-2) - 1 = -0.76: initial normals lean towards (0, 0, -1).
    _INIT_BIAS = (0.0, 0.0, -2.0)

    def __init__(
        self,
        encoder: str = "resnet50_1by2",
        decoder: str = "skip_conv",
        scales: Sequence[int] = (0,),
        width_mult: float = 1.0,
        decoder_channels: Sequence[int] | None = None,
        eps: float = 1e-6,
    ) -> None:
        super().__init__(encoder, decoder, scales, width_mult, decoder_channels)
        self.eps = float(eps)
        with torch.no_grad():
            for conv in self.decoder.output_convs:
                conv.bias.copy_(torch.tensor(self._INIT_BIAS))

    def _activate(self, logits: torch.Tensor) -> torch.Tensor:
        n = 2.0 * torch.sigmoid(logits) - 1.0  # [0, 1] -> [-1, 1]: see the class docstring
        # n / max(|n|, eps) as F.normalize, but by sum of squares: on CPU, torch's vector norm over the
        # channel dim of an NCHW tensor is ~100x slower (10 ms at 128x416).
        return n * (n * n).sum(dim=1, keepdim=True).clamp_min(self.eps**2).rsqrt()
