"""What every loss term shares: the output type, the term registry, image-edge weights, and (from
``reductions``) the masked means and per-pixel distances with their gradients written out."""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from ..geometry.memo import memoized
from .reductions import channel_l1, channel_squared_l2, forward_difference_l1, forward_differences, masked_mean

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
