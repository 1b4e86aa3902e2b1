"""One-line input checks shared by the geometry and loss functions (kornia style)."""

from __future__ import annotations

import torch


def check_map(name: str, x: torch.Tensor, channels: int | None = None) -> None:
    """Raise a ValueError unless ``x`` is a (B, C, H, W) tensor with ``channels`` channels."""
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.dim() != 4 or (channels is not None and x.shape[1] != channels):
        want = f"(B, {channels}, H, W)" if channels is not None else "(B, C, H, W)"
        raise ValueError(f"{name} must have shape {want}, got {tuple(x.shape)}")


def check_matrix(name: str, x: torch.Tensor, n: int, batch: int | None = None) -> None:
    """Raise a ValueError unless ``x`` is a (B, n, n) tensor (with B == ``batch`` when given)."""
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.dim() != 3 or x.shape[-2:] != (n, n) or (batch is not None and x.shape[0] not in (1, batch)):
        b = "B" if batch is None else str(batch)
        raise ValueError(f"{name} must have shape ({b}, {n}, {n}), got {tuple(x.shape)}")


def check_same_hw(**maps: torch.Tensor) -> None:
    """Raise a ValueError unless all maps share batch size, height and width."""
    shapes = {k: (v.shape[0], *v.shape[-2:]) for k, v in maps.items()}
    if len(set(shapes.values())) > 1:
        listing = ", ".join(f"{k} {tuple(v.shape)}" for k, v in maps.items())
        raise ValueError(f"maps must share batch size, height and width: {listing}")
