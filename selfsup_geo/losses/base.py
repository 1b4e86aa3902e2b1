"""What every loss term shares: the output type, masked means, image-edge weights and the term registry."""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import NamedTuple

import torch
from kornia.filters import spatial_gradient
from torch import nn

__all__ = [
    "LossTerm",
    "TermOutput",
    "available_terms",
    "directional_edge_weights",
    "forward_differences",
    "gradient_magnitude_weight",
    "masked_mean",
    "register_term",
]


class TermOutput(NamedTuple):
    """A term's value and, where it has one, its (B, 1, H, W) per-pixel map (for pictures, not for the loss)."""

    loss: torch.Tensor
    map: torch.Tensor | None = None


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
    mask = mask.to(values.dtype)
    return (values * mask).sum() / mask.sum().clamp(min=1.0)


def forward_differences(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``x(q) - x(p)`` for q the right neighbour, (B, C, H, W-1), and the one below, (B, C, H-1, W)."""
    return x[..., :, 1:] - x[..., :, :-1], x[..., 1:, :] - x[..., :-1, :]


def gradient_magnitude_weight(image: torch.Tensor, alpha: float = 1.0, beta: float = 1.0) -> torch.Tensor:
    """Edge weight ``G(p) = exp(-alpha |grad I(p)|_2^beta)`` of L_DN (paper, Sec. "Depth-Normal Consistency").

    The gradient is kornia's normalised Sobel per colour channel; its magnitude is averaged over channels.
    The image is data, so no gradient flows into it (and sqrt(0) is never differentiated).

    Args:
        image: (B, C, H, W) image in [0, 1].

    Returns:
        (B, 1, H, W) weights in (0, 1].
    """
    grad = spatial_gradient(image.detach(), mode="sobel", order=1, normalized=True)  # (B, C, 2, H, W)
    magnitude = grad.pow(2).sum(2).sqrt().mean(1, keepdim=True)
    return torch.exp(-alpha * magnitude.pow(beta))


def directional_edge_weights(image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``exp(-|d_x I|)`` and ``exp(-|d_y I|)`` from forward differences, averaged over colour channels.

    Returns:
        (B, 1, H, W-1) and (B, 1, H-1, W) weights, aligned with :func:`forward_differences`.
    """
    dx, dy = forward_differences(image.detach())
    return torch.exp(-dx.abs().mean(1, keepdim=True)), torch.exp(-dy.abs().mean(1, keepdim=True))


def pad_to_full(right: torch.Tensor, below: torch.Tensor) -> torch.Tensor:
    """Sum neighbour-difference maps (B, 1, H, W-1) and (B, 1, H-1, W) at their pixel p into (B, 1, H, W)."""
    B, _, H, W = below.shape[0], 1, right.shape[-2], below.shape[-1]
    out = right.new_zeros(B, 1, H, W)
    out[..., :, :-1] += right
    out[..., :-1, :] += below
    return out
