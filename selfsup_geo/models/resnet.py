"""ResNet encoders written from scratch (no torchvision, no pretrained weights).

``resnet50_1by2`` is the encoder of the paper (and of Depth-VO-Feat, Zhan et al. CVPR 2018): ResNet50's
bottleneck layout with half the channels. ``resnet18_small`` is a narrow basic-block ResNet18 for CPU runs.
Every encoder returns the features at strides 2, 4, 8, 16, 32 (stem conv, then the four stages), which the
decoders use as skip connections.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from selfsup_geo.models.common import unknown_name_error


class BasicBlock(nn.Module):
    """ResNet18/34 block: two 3x3 convs. ``width`` is the output width (expansion 1)."""

    expansion = 1

    def __init__(self, in_channels: int, width: int, stride: int = 1) -> None:
        super().__init__()
        out = width * self.expansion
        self.conv1 = nn.Conv2d(in_channels, width, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, out, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(out)
        self.relu = nn.ReLU(inplace=True)
        self.shortcut = _projection(in_channels, out, stride)

    @property
    def last_bn(self) -> nn.BatchNorm2d:
        return self.bn2

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return self.relu(y + self.shortcut(x))


class Bottleneck(nn.Module):
    """ResNet50 block: 1x1 reduce to ``width``, 3x3 (carries the stride), 1x1 expand to ``4 * width``.

    The stride sits on the 3x3 conv ("ResNet v1.5"); Caffe's ResNet50 (Depth-VO-Feat) puts it on the first
    1x1, which skips three quarters of the input pixels. Same parameter count, slightly better features.
    """

    expansion = 4

    def __init__(self, in_channels: int, width: int, stride: int = 1) -> None:
        super().__init__()
        out = width * self.expansion
        self.conv1 = nn.Conv2d(in_channels, width, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, width, 3, stride, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(width)
        self.conv3 = nn.Conv2d(width, out, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(out)
        self.relu = nn.ReLU(inplace=True)
        self.shortcut = _projection(in_channels, out, stride)

    @property
    def last_bn(self) -> nn.BatchNorm2d:
        return self.bn3

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.relu(self.bn1(self.conv1(x)))
        y = self.relu(self.bn2(self.conv2(y)))
        y = self.bn3(self.conv3(y))
        return self.relu(y + self.shortcut(x))


def _projection(in_channels: int, out_channels: int, stride: int) -> nn.Module:
    if stride == 1 and in_channels == out_channels:
        return nn.Identity()
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, 1, stride, bias=False), nn.BatchNorm2d(out_channels)
    )


BLOCKS = {"basic": BasicBlock, "bottleneck": Bottleneck}


class ResNetEncoder(nn.Module):
    """Generic ResNet trunk returning a feature pyramid.

    Args:
        block: ``"bottleneck"`` or ``"basic"``.
        layers: number of blocks per stage, e.g. ``(3, 4, 6, 3)``.
        widths: bottleneck (or basic) width per stage; a stage outputs ``width * expansion`` channels.
        stem_channels: channels of the 7x7 stride-2 stem conv.
        in_channels: input channels (3 for RGB).
        zero_init_residual: zero the last BN of every block so each block starts as the identity, which
            makes training from scratch without pretrained weights markedly more stable.

    Shapes:
        input (B, in_channels, H, W) -> list of 5 tensors (B, out_channels[i], ceil(H / 2^(i+1)), ...),
        strides 2, 4, 8, 16, 32.
    """

    def __init__(
        self,
        block: str = "bottleneck",
        layers: tuple[int, ...] | list[int] = (3, 4, 6, 3),
        widths: tuple[int, ...] | list[int] = (32, 64, 128, 256),
        stem_channels: int = 64,
        in_channels: int = 3,
        zero_init_residual: bool = True,
    ) -> None:
        super().__init__()
        if block not in BLOCKS:
            raise unknown_name_error("block", block, BLOCKS)
        if len(layers) != 4 or len(widths) != 4:
            raise ValueError(f"layers and widths need 4 entries (one per stage), got {layers} and {widths}")
        block_cls = BLOCKS[block]
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, stem_channels, 7, 2, 3, bias=False),
            nn.BatchNorm2d(stem_channels),
            nn.ReLU(inplace=True),
        )
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        stages, channels = [], stem_channels
        for i, (n, w) in enumerate(zip(layers, widths)):
            stride = 1 if i == 0 else 2
            blocks = [block_cls(channels, int(w), stride)]
            channels = int(w) * block_cls.expansion
            blocks += [block_cls(channels, int(w)) for _ in range(int(n) - 1)]
            stages.append(nn.Sequential(*blocks))
        self.stages = nn.ModuleList(stages)
        self.out_channels: list[int] = [stem_channels] + [int(w) * block_cls.expansion for w in widths]
        self._init_weights(zero_init_residual)

    def _init_weights(self, zero_init_residual: bool) -> None:
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        if zero_init_residual:
            for m in self.modules():
                if isinstance(m, (BasicBlock, Bottleneck)):
                    nn.init.zeros_(m.last_bn.weight)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.stem(x)
        features = [x]
        x = self.maxpool(x)
        for stage in self.stages:
            x = stage(x)
            features.append(x)
        return features


@dataclass(frozen=True)
class _Preset:
    block: str
    layers: tuple[int, ...]
    widths: tuple[int, ...]
    stem_channels: int


ENCODERS: dict[str, _Preset] = {
    # Depth-VO-Feat's ResNet50-1by2: outputs 64 (stem) / 128 / 256 / 512 / 1024.
    "resnet50_1by2": _Preset("bottleneck", (3, 4, 6, 3), (32, 64, 128, 256), 64),
    # Quarter-width ResNet18 for CPU runs: outputs 16 / 16 / 32 / 64 / 128.
    "resnet18_small": _Preset("basic", (2, 2, 2, 2), (16, 32, 64, 128), 16),
}


def build_encoder(
    name: str = "resnet50_1by2", width_mult: float = 1.0, in_channels: int = 3
) -> ResNetEncoder:
    """Build a named encoder; ``width_mult`` scales every width (stem included) of the preset.

    >>> enc = build_encoder("resnet50_1by2")
    >>> enc.out_channels
    [64, 128, 256, 512, 1024]
    """
    if name not in ENCODERS:
        raise unknown_name_error("encoder", name, ENCODERS)
    if width_mult <= 0:
        raise ValueError(f"width_mult must be > 0, got {width_mult}")
    p = ENCODERS[name]

    def scale(c: int) -> int:
        return max(1, round(c * width_mult))

    return ResNetEncoder(
        p.block, p.layers, tuple(scale(w) for w in p.widths), scale(p.stem_channels), in_channels
    )
