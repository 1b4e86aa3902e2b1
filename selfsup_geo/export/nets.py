"""What is exported: the nets of a SelfSupGeoModule as deployable modules with named inputs and outputs
(:class:`NetSpec`), and random example inputs for them."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from .errors import ExportError

__all__ = ["NETS", "FinestScale", "NetSpec", "Pose", "deployable_nets", "random_inputs"]

NETS = ("depth", "normal", "pose")


class FinestScale(nn.Module):
    """A DepthNet / NormalNet reduced to its finest-scale output, (B, C, H, W)."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net
        scales = tuple(getattr(net, "scales", (0,)))
        # With several scales the outputs come in the order of ``scales``.
        self.index = scales.index(min(scales))
        self.several = len(scales) > 1

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        out = self.net(image)
        return out[self.index] if self.several else out


class Pose(nn.Module):
    """PoseNet with named inputs: (image_t, image_prev) -> (T_t_to_prev (B, 4, 4), pose_vec (B, 6))."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net

    def forward(self, image_t: torch.Tensor, image_prev: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.net(image_t, image_prev)


@dataclass
class NetSpec:
    """One net to export: its module (eval mode) and the names of its inputs and outputs."""

    name: str
    module: nn.Module
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]


def deployable_nets(module, names: list[str] | None = None) -> list[NetSpec]:
    """The nets of a SelfSupGeoModule to export; ``names`` from :data:`NETS`, None for every net it has."""
    available = {
        "depth": NetSpec("depth_net", FinestScale(module.depth_net), ("image",), ("inv_depth",)),
        "pose": NetSpec(
            "pose_net", Pose(module.pose_net), ("image_t", "image_prev"), ("T_t_to_prev", "pose_vec")
        ),
    }
    if module.normal_net is not None:
        available["normal"] = NetSpec("normal_net", FinestScale(module.normal_net), ("image",), ("normals",))
    for spec in available.values():
        spec.module.eval()
    if names is None:
        return [available[n] for n in NETS if n in available]
    unknown = [n for n in names if n not in NETS]
    if unknown or not names:
        raise ExportError(f"nets={list(names)}: unknown {unknown or 'empty list'}; choose from {list(NETS)}")
    if "normal" in names and "normal" not in available:
        raise ExportError("nets includes 'normal', but this checkpoint's model has no NormalNet")
    return [available[n] for n in names]


def random_inputs(spec: NetSpec, batch: int, height: int, width: int, seed: int) -> tuple[torch.Tensor, ...]:
    """Uniform [0, 1) images, one (batch, 3, height, width) tensor per input of the net."""
    generator = torch.Generator().manual_seed(seed)
    return tuple(torch.rand(batch, 3, height, width, generator=generator) for _ in spec.inputs)
