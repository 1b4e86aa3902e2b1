"""What a shader is given: the hits of one material in a view (``Hits``) and their primitives' parameters
(``Params``, rows of ``scene``'s (M, NUM_PARAMS) float32 table), gathered lazily and once per column."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Hits", "Params"]


class Params:
    """Parameters of the primitives hit by a group of N hits (rows of ``scene``'s (M, NUM_PARAMS) float32 table).

    ``col(j)``: parameter j per hit, (N,), or one float32 scalar when all hits share a primitive; ``rgb(j)``:
    parameters j..j+2 as a colour, (3, N) or (3, 1); ``seed(offset)``: the texture seed (int64) plus ``offset``.
    """

    def __init__(self, table_t: np.ndarray, prim: np.ndarray) -> None:
        """``table_t``: the parameter table transposed, (NUM_PARAMS, M); ``prim``: primitive index per hit."""
        self.single = len(prim) > 0 and bool(np.all(prim == prim[0]))
        self.table_t, self.prim, self._cache = table_t, prim, {}
        self.row = table_t[:, prim[0]] if self.single else None

    @staticmethod
    def from_rows(p: np.ndarray) -> Params:
        """From an (N or 1, NUM_PARAMS) array of rows (one row: shared by all hits)."""
        p = np.asarray(p, np.float32)
        return Params(np.ascontiguousarray(p.T), np.arange(len(p)))

    def col(self, j: int):
        if self.single:
            return self.row[j]
        if j not in self._cache:
            self._cache[j] = self.table_t[j].take(self.prim)
        return self._cache[j]

    def rgb(self, j: int, at: np.ndarray | None = None) -> np.ndarray:
        """Parameters j..j+2 per hit, (3, N), or of the hits ``at`` (indices) only, (3, len(at))."""
        if self.single:
            return self.row[j : j + 3, None]
        if at is not None:
            return self.table_t[j : j + 3].take(self.prim[at], axis=1)
        key = ("rgb", j)
        if key not in self._cache:
            self._cache[key] = self.table_t[j : j + 3].take(self.prim, axis=1)
        return self._cache[key]

    def indices(self, n: int) -> np.ndarray:
        """The primitive of each of the n hits, (n,) (a broadcast view when all share one, as ``from_rows`` of one
        row gives): what a compiled shader indexes ``table_t`` with."""
        if len(self.prim) == n:
            return self.prim
        if not self.single:
            raise ValueError(f"Params: {len(self.prim)} primitive indices for {n} hits; expected {n} or one shared")
        return np.broadcast_to(self.prim[:1], (n,))

    def seed(self, offset: int = 0):
        return self.col(6).astype(np.int64) + offset


class Hits(NamedTuple):
    """The hits of one material (or one facade style) in a view, see the module docstring; ``p`` is ``Params``."""

    pts: np.ndarray
    face: np.ndarray
    uv: np.ndarray
    fp: np.ndarray
    p: Params
