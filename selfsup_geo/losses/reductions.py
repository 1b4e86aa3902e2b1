"""Masked means and per-pixel distances of maps, with their gradients written out.

Each is one autograd function where autograd's record of the formula would be several nodes and passes over the
maps; while ``torch.compile`` traces, each is the plain formula instead (a compiled graph fuses that itself). The
gradients are checked against the formulas by float64 gradchecks (tests/test_loss_kernels.py).
"""

from __future__ import annotations

import torch
from torch.autograd.function import once_differentiable

__all__ = ["channel_l1", "channel_squared_l2", "forward_difference_l1", "forward_differences", "masked_mean"]


def masked_mean(values: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Mean of (B, 1, H, W) ``values`` over the pixels where ``mask`` is true; 0 (not NaN) when none is."""
    if mask is None:
        return values.mean()
    if values.shape != mask.shape or mask.requires_grad or torch.compiler.is_compiling():  # as autograd records it
        mask = mask.to(values.dtype)
        return (values * mask).sum() / mask.sum().clamp(min=1.0)
    return _MaskedMean.apply(values, mask)


class _MaskedMean(torch.autograd.Function):
    """``sum(values * mask) / max(sum(mask), 1)`` of same-shaped maps: the product and its sum in one pass
    (a dot product), and the gradient ``mask / count`` written in one pass."""

    @staticmethod
    def forward(ctx, values, mask):
        weights = mask.to(values.dtype).reshape(-1)
        count = weights.sum().clamp_(min=1.0)
        ctx.save_for_backward(weights, count)
        ctx.shape = values.shape
        return torch.dot(values.reshape(-1), weights) / count

    @staticmethod
    @once_differentiable
    def backward(ctx, grad):
        weights, count = ctx.saved_tensors
        return (weights * (grad / count)).view(ctx.shape), None


def channel_l1(a: torch.Tensor, b: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
    """``scale * sum_c |a_c - b_c|`` of two (B, C, H, W) maps: (B, 1, H, W), differentiable in both.

    ``(a - b).abs().sum(1, keepdim=True)`` with the gradient written out: ``scale * sign(a - b) * g`` into ``a``
    and its negative into ``b``, the negation folded into the (B, 1, H, W) gradient when only ``b`` needs one (the
    warped view of L_P). Autograd's record of the same takes a sign pass, a product and a negation over the C
    channels; this is a sign and one product.
    """
    if torch.compiler.is_compiling():  # a compiled graph fuses the plain formula itself
        return scale * (a - b).abs().sum(1, keepdim=True)
    return _ChannelDistance.apply(a, b, float(scale), False)


def channel_squared_l2(a: torch.Tensor, b: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
    """``scale * sum_c (a_c - b_c)^2`` of two (B, C, H, W) maps: (B, 1, H, W), differentiable in both; the
    gradient ``2 scale (a - b) g`` written out (autograd's ``pow`` backward takes three passes over the channels
    where this takes one)."""
    if torch.compiler.is_compiling():
        return scale * (a - b).pow(2).sum(1, keepdim=True)
    return _ChannelDistance.apply(a, b, float(scale), True)


class _ChannelDistance(torch.autograd.Function):
    """``scale * sum_c f(a_c - b_c)`` with f = |.| or (.)^2, and its gradient ``scale f'(a - b) g`` into ``a`` and
    its negative into ``b`` (the negation folded into the (B, 1, H, W) gradient when only ``b`` needs one)."""

    @staticmethod
    def forward(ctx, a, b, scale, squared):
        difference = a - b
        ctx.save_for_backward(difference)
        ctx.scale, ctx.squared = scale, squared
        out = (difference * difference if squared else difference.abs()).sum(1, keepdim=True)
        return out.mul_(scale) if scale != 1.0 else out

    @staticmethod
    @once_differentiable
    def backward(ctx, grad):
        (difference,) = ctx.saved_tensors
        need_a, need_b = ctx.needs_input_grad[:2]
        g = grad * ctx.scale if ctx.scale != 1.0 else grad

        def times_derivative(g):  # f'(difference) * g, a new map
            return difference * (2.0 * g) if ctx.squared else torch.sign(difference).mul_(g)

        if need_a:
            g_a = times_derivative(g)
            return g_a, (-g_a if need_b else None), None, None
        if need_b:
            return None, times_derivative(-g), None, None
        return None, None, None, None


def forward_difference_l1(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``sum_c |x_c(q) - x_c(p)|`` of a (B, C, H, W) map for q the right neighbour, (B, 1, H, W-1), and the one
    below, (B, 1, H-1, W): :func:`forward_differences` reduced by an L1 norm over the channels.

    The gradient is written out: each difference's ``sign * g`` goes to its two pixels in one (B, C, H, W)
    buffer, where autograd's record of the slices fills and copies a full-size map per slice and adds them up.
    """
    if torch.compiler.is_compiling():
        dx, dy = forward_differences(x)
        return dx.abs().sum(1, keepdim=True), dy.abs().sum(1, keepdim=True)
    return _ForwardDifferenceL1.apply(x)


class _ForwardDifferenceL1(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x):
        dx, dy = forward_differences(x)
        ctx.save_for_backward(dx, dy)
        return dx.abs().sum(1, keepdim=True), dy.abs().sum(1, keepdim=True)

    @staticmethod
    @once_differentiable
    def backward(ctx, g_right, g_below):
        dx, dy = ctx.saved_tensors
        B, C, H, W = dx.shape[0], dx.shape[1], dx.shape[2], dy.shape[3]
        grad = dx.new_zeros(B, C, H, W)
        if g_right is not None:
            s = torch.sign(dx).mul_(g_right)
            grad[..., 1:] += s
            grad[..., :-1] -= s
        if g_below is not None:
            s = torch.sign(dy).mul_(g_below)
            grad[..., 1:, :] += s
            grad[..., :-1, :] -= s
        return grad


def forward_differences(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``x(q) - x(p)`` for q the right neighbour, (B, C, H, W-1), and the one below, (B, C, H-1, W)."""
    return x[..., :, 1:] - x[..., :, :-1], x[..., 1:, :] - x[..., :-1, :]
