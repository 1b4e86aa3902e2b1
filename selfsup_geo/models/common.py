"""Small helpers shared by the nets: input checks, input normalisation, conv blocks."""

from __future__ import annotations

import torch
from torch import nn

# ImageNet-like statistics; the nets are trained from scratch, so these only need to centre the input
# roughly (monodepth2 uses the same constants).
IMAGE_MEAN = 0.45
IMAGE_STD = 0.225


def check_image(image: torch.Tensor, name: str = "image", channels: int = 3) -> None:
    """Raise unless ``image`` is a float tensor of shape (B, channels, H, W) (TypeError for a non-tensor)."""
    if not isinstance(image, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor of shape (B, {channels}, H, W), got {type(image)}")
    if image.ndim != 4 or image.shape[1] != channels:
        raise ValueError(
            f"{name} must have shape (B, {channels}, H, W) with values in [0, 1], got {tuple(image.shape)}"
        )
    if not image.is_floating_point():
        raise ValueError(
            f"{name} must be a float tensor of shape (B, {channels}, H, W) in [0, 1], got dtype {image.dtype}"
        )


def normalize_image(image: torch.Tensor) -> torch.Tensor:
    """Map an image in [0, 1] to roughly zero mean, unit variance: (x - 0.45) / 0.225."""
    return (image - IMAGE_MEAN) / IMAGE_STD


def cat_channels(tensors: list[torch.Tensor]) -> torch.Tensor:
    """``torch.cat(tensors, dim=1)`` whose gradients come back in each input's own memory layout.

    Autograd's ``cat`` hands each input a channel slice of the output's gradient; on NHWC-strided (channels_last)
    maps such a slice is neither NCHW nor NHWC, and the bilinear upsampling's and the convolutions' backward
    passes run slow paths on it (the decoder's upsampling backward 7x slower at 128x416). Here each slice is
    made contiguous in the layout its input had. Without a gradient to take, and while a graph is traced or
    exported (TorchScript and ONNX cannot hold a Python autograd function), it is ``torch.cat`` itself.
    """
    if (not torch.is_grad_enabled() or not any(t.requires_grad for t in tensors) or torch.jit.is_tracing()
            or torch.jit.is_scripting() or torch.onnx.is_in_onnx_export()):
        return torch.cat(tensors, dim=1)
    return _CatChannels.apply(*tensors)


class _CatChannels(torch.autograd.Function):
    @staticmethod
    def forward(ctx, *tensors: torch.Tensor) -> torch.Tensor:
        ctx.widths = [t.shape[1] for t in tensors]
        ctx.formats = [torch.channels_last if t.dim() == 4 and not t.is_contiguous()
                       and t.is_contiguous(memory_format=torch.channels_last) else torch.contiguous_format
                       for t in tensors]
        return torch.cat(tensors, dim=1)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        return tuple(g.contiguous(memory_format=f) for g, f in zip(grad.split(ctx.widths, dim=1), ctx.formats))


def conv_bn_relu(in_channels: int, out_channels: int, kernel_size: int = 3, stride: int = 1) -> nn.Sequential:
    """Conv (no bias, BN follows) + BatchNorm + ReLU, 'same' padding for odd kernels."""
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, kernel_size, stride, padding=kernel_size // 2, bias=False),
        nn.BatchNorm2d(out_channels),
        nn.ReLU(inplace=True),
    )


def unknown_name_error(kind: str, name: str, options) -> ValueError:
    """A ``ValueError`` naming the bad option and listing the valid ones."""
    return ValueError(f"unknown {kind} {name!r}; available: {', '.join(sorted(options))}")
