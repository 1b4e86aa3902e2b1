"""What a loss evaluation returns: the total, each term's weighted and raw value, and the maps made when read."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field

import torch

__all__ = ["CompositeOutput", "TermMaps"]


@dataclass
class CompositeOutput:
    """Everything a loss evaluation produced.

    Attributes:
        total: scalar, the weighted sum that is optimised.
        weighted: term name -> weighted scalar (``weight * value``), what is logged as ``loss_<name>``.
        raw: term name -> unweighted scalar.
        maps: term name -> (B, 1, H, W) per-pixel map (unweighted, detached), for terms that have one; made on
            first reading (:class:`TermMaps`).
    """

    total: torch.Tensor
    weighted: dict[str, torch.Tensor] = field(default_factory=dict)
    raw: dict[str, torch.Tensor] = field(default_factory=dict)
    maps: Mapping[str, torch.Tensor] = field(default_factory=dict)

    def log_dict(self, prefix: str) -> dict[str, torch.Tensor]:
        """``{prefix}/loss`` and ``{prefix}/loss_<term>`` for every term, detached."""
        out = {f"{prefix}/loss": self.total.detach()}
        out.update({f"{prefix}/loss_{k}": v.detach() for k, v in self.weighted.items()})
        return out


class TermMaps(Mapping):
    """The terms' per-pixel maps, each made when it is first read.

    A term gives its map as a tensor or as a function that makes it (:class:`~selfsup_geo.losses.TermOutput`);
    the function runs at the first ``maps[name]`` and its result is kept. Training reads no map, so it pays for
    none (the maps of the paper's six terms were some 25 full-size passes per pyramid level).
    """

    def __init__(self, makers: Mapping[str, torch.Tensor | Callable[[], torch.Tensor]] | None = None):
        self._makers = dict(makers or {})
        self._made: dict[str, torch.Tensor] = {}

    def __getitem__(self, name: str) -> torch.Tensor:
        if name not in self._made:
            maker = self._makers[name]
            self._made[name] = maker() if callable(maker) else maker
        return self._made[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._makers)

    def __len__(self) -> int:
        return len(self._makers)

    def __repr__(self) -> str:
        return f"TermMaps({', '.join(self._makers)})"
