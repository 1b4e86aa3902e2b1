"""What every loss term shares: the output type, masked means, image-edge weights and the term registry."""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn
from torch.autograd.function import once_differentiable

from ..geometry.memo import memoized

__all__ = [
    "LossTerm",
    "TermOutput",
    "available_terms",
    "channel_l1",
    "channel_squared_l2",
    "directional_edge_weights",
    "forward_difference_l1",
    "forward_differences",
    "gradient_magnitude_weight",
    "image_gradients",
    "masked_mean",
    "register_term",
    "without_scale_gradient",
]


class _TermOutputFields(NamedTuple):
    loss: torch.Tensor
    map: torch.Tensor | Callable[[], torch.Tensor] | None = None


class TermOutput(_TermOutputFields):
    """A term's value and, where it has one, its (B, 1, H, W) per-pixel map (for pictures, not for the loss).

    The map may be given as a function of no arguments that makes it: it is then made only when someone reads it
    (``output.map``, or :attr:`~selfsup_geo.losses.CompositeOutput.maps`: the visualisation callback does, a
    training step does not), once, so the passes that build a picture are not paid at every step and pyramid
    level. ``output.map`` is always the tensor (or None); ``output[1]`` is what the term gave.
    """

    __slots__ = ()

    def __new__(cls, loss: torch.Tensor, map: torch.Tensor | Callable[[], torch.Tensor] | None = None):
        if callable(map) and not isinstance(map, _MadeOnce):
            map = _MadeOnce(map)
        return super().__new__(cls, loss, map)

    @property
    def map(self) -> torch.Tensor | None:
        made = self[1]
        return made() if callable(made) else made


class _MadeOnce:
    """A function of no arguments, called at most once: later calls return the first call's result."""

    __slots__ = ("_make", "_result")

    def __init__(self, make: Callable[[], torch.Tensor]):
        self._make, self._result = make, None

    def __call__(self) -> torch.Tensor:
        if self._make is not None:
            self._result, self._make = self._make(), None  # drops what the function held
        return self._result


class LossTerm(nn.Module):
    """Base class of loss terms.

    A term's ``forward`` takes keyword-only arguments named after the batch and prediction keys it needs
    (``image``, ``inv_depth``, ``normals``, ``K``, ``T_t_to_prev``, ...) and returns a :class:`TermOutput`.
    :class:`~selfsup_geo.losses.CompositeLoss` reads those names off the signature and passes just those.
    """

    def forward(self, **inputs: torch.Tensor) -> TermOutput:  # pragma: no cover - interface
        raise NotImplementedError

    def needs(self) -> set[str]:
        """Inputs this term will read: by default every name its ``forward`` takes. Terms whose options switch
        inputs off (PhotometricLoss(temporal=False)) narrow it, so that the model skips those predictions."""
        params = inspect.signature(self.forward).parameters.values()
        return {p.name for p in params if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}


_REGISTRY: dict[str, type[LossTerm]] = {}


def register_term(name: str) -> Callable[[type[LossTerm]], type[LossTerm]]:
    """Class decorator: make a :class:`LossTerm` available to loss configs under ``name``."""

    def wrap(cls: type[LossTerm]) -> type[LossTerm]:
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"loss term name {name!r} is already taken by {_REGISTRY[name].__qualname__}")
        _REGISTRY[name] = cls
        cls.term_name = name
        return cls

    return wrap


def available_terms() -> dict[str, type[LossTerm]]:
    """Registered term names and their classes."""
    return dict(sorted(_REGISTRY.items()))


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
    return _ChannelL1.apply(a, b, float(scale))


class _ChannelL1(torch.autograd.Function):
    @staticmethod
    def forward(ctx, a, b, scale):
        difference = a - b
        ctx.save_for_backward(difference)
        ctx.scale = scale
        out = difference.abs().sum(1, keepdim=True)
        return out.mul_(scale) if scale != 1.0 else out

    @staticmethod
    @once_differentiable
    def backward(ctx, grad):
        (difference,) = ctx.saved_tensors
        need_a, need_b = ctx.needs_input_grad[:2]
        g = grad * ctx.scale if ctx.scale != 1.0 else grad
        if need_a:
            g_a = torch.sign(difference).mul_(g)
            return g_a, (-g_a if need_b else None), None
        if need_b:
            return None, torch.sign(difference).mul_(-g), None
        return None, None, None


def channel_squared_l2(a: torch.Tensor, b: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
    """``scale * sum_c (a_c - b_c)^2`` of two (B, C, H, W) maps: (B, 1, H, W), differentiable in both; the
    gradient ``2 scale (a - b) g`` written out (autograd's ``pow`` backward takes three passes over the channels
    where this takes one)."""
    if torch.compiler.is_compiling():
        return scale * (a - b).pow(2).sum(1, keepdim=True)
    return _ChannelSquaredL2.apply(a, b, float(scale))


class _ChannelSquaredL2(torch.autograd.Function):
    @staticmethod
    def forward(ctx, a, b, scale):
        difference = a - b
        ctx.save_for_backward(difference)
        ctx.scale = scale
        out = (difference * difference).sum(1, keepdim=True)
        return out.mul_(scale) if scale != 1.0 else out

    @staticmethod
    @once_differentiable
    def backward(ctx, grad):
        (difference,) = ctx.saved_tensors
        need_a, need_b = ctx.needs_input_grad[:2]
        if need_a:
            g_a = difference * (2.0 * ctx.scale * grad)
            return g_a, (-g_a if need_b else None), None
        if need_b:
            return None, difference * (-2.0 * ctx.scale * grad), None
        return None, None, None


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


def image_gradients(image: torch.Tensor) -> torch.Tensor:
    """Normalised Sobel gradients (d/dx, d/dy) of every channel, replicate borders: kornia's
    ``spatial_gradient(image, "sobel", order=1, normalized=True)`` (to float rounding; tested).

    Args:
        image: (B, C, H, W).

    Returns:
        (B, C, 2, H, W).
    """
    return torch.stack(_sobel(image), 2)


def _sobel(image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(d/dx, d/dy), each (B, C, H, W), of :func:`image_gradients`, as the separable products of Sobel's kernel,
    ``[1, 2, 1]^T [-1, 0, 1] / 8`` and its transpose: a central difference along one axis, then a [1, 2, 1] / 8
    smoothing along the other. Four times faster forward than oneDNN's depthwise 3x3 convolution of the same kernel
    on the CPU (17 against 4 ms for a batch of 4 at 128x416, one thread), which kornia's call and the previous form
    of this function ran; 1/8 is a power of two, so the scaling is exact."""
    padded = F.pad(image, (1, 1, 1, 1), mode="replicate")  # (B, C, H + 2, W + 2)
    dx = padded[..., :, 2:] - padded[..., :, :-2]  # (B, C, H + 2, W)
    dy = padded[..., 2:, :] - padded[..., :-2, :]  # (B, C, H, W + 2)
    gx = dx[..., 1:-1, :] * 2.0
    gx += dx[..., :-2, :]
    gx += dx[..., 2:, :]
    gy = dy[..., :, 1:-1] * 2.0
    gy += dy[..., :, :-2]
    gy += dy[..., :, 2:]
    return gx.mul_(0.125), gy.mul_(0.125)


@memoized
def gradient_magnitude_weight(image: torch.Tensor, alpha: float = 1.0, beta: float = 1.0) -> torch.Tensor:
    """Edge weight ``G(p) = exp(-alpha |grad I(p)|_2^beta)`` of L_DN (paper, Sec. "Depth-Normal Consistency").

    The gradient is kornia's normalised Sobel per colour channel (:func:`image_gradients`); its magnitude is
    averaged over channels. The image is data, so no gradient flows into it (and sqrt(0) is never differentiated).

    Args:
        image: (B, C, H, W) image in [0, 1].

    Returns:
        (B, 1, H, W) weights in (0, 1].
    """
    gx, gy = _sobel(image.detach())
    magnitude = torch.addcmul(gx * gx, gy, gy).sqrt_().mean(1, keepdim=True)
    return torch.exp(-alpha * magnitude.pow(beta))


@memoized
def directional_edge_weights(image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``exp(-|d_x I|)`` and ``exp(-|d_y I|)`` from forward differences, averaged over colour channels.

    Returns:
        (B, 1, H, W-1) and (B, 1, H-1, W) weights, aligned with :func:`forward_differences`.
    """
    dx, dy = forward_differences(image.detach())
    return torch.exp(-dx.abs().mean(1, keepdim=True)), torch.exp(-dy.abs().mean(1, keepdim=True))


def without_scale_gradient(inv_depth: torch.Tensor) -> torch.Tensor:
    """``inv_depth`` with the same value and no gradient along a uniform scaling of each image's inverse depth.

    ``D_inv * m / m`` with ``m`` the image's mean inverse depth, detached in the numerator only. A prior on the
    inverse depth in its own units (the smoothness ``|D_inv(q) - D_inv(p)|``, L_DN's ``|D_inv(p) c_pq - D_inv(q)
    c_pp|``) is lowered by shrinking the inverse depth, i.e. by pushing the surfaces away, and where the photometric
    term is weak (low texture) a strong prior does exactly that. Of ``L(without_scale_gradient(x))`` the value is
    ``L(x)``, so weights keep their meaning, and the gradient ``g`` satisfies ``<g, x> = 0`` per image: no step
    along ``x -> s x``. (monodepth2 divides the disparity by its mean before its smoothness for the same reason,
    after Wang et al., CVPR 2018; that changes the value and the weight's meaning too.)

    Args:
        inv_depth: (B, 1, H, W).
    """
    mean = inv_depth.mean(dim=(1, 2, 3), keepdim=True)
    return inv_depth * (mean.detach() / mean)


def pad_to_full(right: torch.Tensor, below: torch.Tensor) -> torch.Tensor:
    """Sum neighbour-difference maps (B, 1, H, W-1) and (B, 1, H-1, W) at their pixel p into (B, 1, H, W)."""
    B, _, H, W = below.shape[0], 1, right.shape[-2], below.shape[-1]
    out = right.new_zeros(B, 1, H, W)
    out[..., :, :-1] += right
    out[..., :-1, :] += below
    return out
