"""PoseNet of Depth-VO-Feat (Zhan et al. CVPR 2018), used unchanged by the paper.

Paper, "Network Architecture": "For the pose network, we use the one proposed in [Depth-VO-Feat]."
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from selfsup_geo.geometry import pose_vec_to_mat
from selfsup_geo.models.common import check_image, normalize_image


class PoseNet(nn.Module):
    """Two frames -> relative motion ``T_t_to_prev`` (metric, since the depth is metric from stereo).

    Stride-2 convs 16-32-64-128-256-256 (kernels 7, 5, 3, 3, 3, 3) with ReLU, then global average pooling
    (Depth-VO-Feat flattens a fixed 160x608 map instead; pooling lets any input size through) and fully
    connected 512-512-6. The last layer starts at zero, so the initial motion is exactly the identity.
    The raw output is multiplied by ``translation_scale`` (metres) and ``rotation_scale`` (radians) so
    that early updates move the pose only a little; rotations between frames are small (~0.01 rad).

    Args:
        translation_scale: factor on the three translation outputs.
        rotation_scale: factor on the three axis-angle outputs.
        batch_norm: BatchNorm after each conv (Depth-VO-Feat has none).
        channels, kernels: the conv stack, one entry per layer (all stride 2).
        fc_channels: widths of the hidden fully connected layers.

    Shapes:
        image_t, image_prev (B, 3, H, W) in [0, 1] -> T_t_to_prev (B, 4, 4), pose_vec (B, 6) = [t, omega].

    Example:
        >>> T, vec = PoseNet()(torch.rand(2, 3, 64, 96), torch.rand(2, 3, 64, 96))
        >>> T.shape, vec.shape
        (torch.Size([2, 4, 4]), torch.Size([2, 6]))
    """

    def __init__(
        self,
        translation_scale: float = 1.0,
        rotation_scale: float = 0.01,
        batch_norm: bool = False,
        channels: Sequence[int] = (16, 32, 64, 128, 256, 256),
        kernels: Sequence[int] = (7, 5, 3, 3, 3, 3),
        fc_channels: Sequence[int] = (512, 512),
    ) -> None:
        super().__init__()
        if len(channels) != len(kernels):
            raise ValueError(f"channels and kernels need one entry per conv, got {channels} and {kernels}")
        layers, prev = [], 6
        for c, k in zip(channels, kernels):
            c, k = int(c), int(k)
            layers.append(nn.Conv2d(prev, c, k, 2, k // 2, bias=not batch_norm))
            if batch_norm:
                layers.append(nn.BatchNorm2d(c))
            layers.append(nn.ReLU(inplace=True))
            prev = c
        self.convs = nn.Sequential(*layers)
        fcs = []
        for c in fc_channels:
            fcs += [nn.Linear(prev, int(c)), nn.ReLU(inplace=True)]
            prev = int(c)
        self.fc = nn.Sequential(*fcs)
        self.out = nn.Linear(prev, 6)
        scale = [float(translation_scale)] * 3 + [float(rotation_scale)] * 3
        self.register_buffer("output_scale", torch.tensor(scale), persistent=False)
        self._init_weights()

    def _init_weights(self) -> None:
        for m in self.modules():
            if isinstance(m, (nn.Conv2d, nn.Linear)):
                nn.init.kaiming_normal_(m.weight, nonlinearity="relu")
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
        # Identity motion at the start (Depth-VO-Feat: zero-initialised last layer).
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, image_t: torch.Tensor, image_prev: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        check_image(image_t, "image_t")
        check_image(image_prev, "image_prev")
        if image_t.shape != image_prev.shape:
            raise ValueError(
                f"image_t and image_prev must have the same shape, got {tuple(image_t.shape)} "
                f"and {tuple(image_prev.shape)}"
            )
        # Order as Depth-VO-Feat: the frame the motion starts from comes first.
        x = normalize_image(torch.cat([image_t, image_prev], dim=1))
        x = self.convs(x).mean(dim=(2, 3))
        vec = self.out(self.fc(x)) * self.output_scale
        return pose_vec_to_mat(vec), vec
