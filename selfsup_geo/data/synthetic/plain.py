"""Textureless surfaces: a share of a street's primitives painted in one flat colour (docs/data.md, "Textureless
surfaces"), the case where photometric matching is ambiguous."""

from __future__ import annotations

import numpy as np

from .raycast import Primitives
from .scene import PLAIN
from .textures import hash2

__all__ = ["check_plain_share", "paint_plain"]


def check_plain_share(value) -> float:
    """``plain_share`` as a float in [0, 1]; a ValueError naming it otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.number)) or not 0.0 <= value <= 1.0:
        raise ValueError(f"plain_share must be a number in [0, 1] (a share of the surfaces), got {value!r}")
    return float(value)


def paint_plain(prims: Primitives, share: float) -> Primitives:
    """``prims`` with a ``share`` of them (each primitive on its own) given the PLAIN material: their colour A
    everywhere, no texture. Lit, a plain plane is one colour and a plain box one colour per face: the textureless
    surfaces on which photometric matching is ambiguous (docs/data.md, "Textureless surfaces").

    A primitive is plain when a hash of its texture seed falls below ``share``: the same primitive is plain in
    every view, every stretch of its street and every ``share`` above it (a larger share only adds surfaces).
    """
    share = check_plain_share(share)
    if share == 0.0:
        return prims
    draw = hash2(prims.params[:, 6].astype(np.int64), np.zeros(len(prims), np.int64), _PLAIN_SALT)
    material = np.where(draw < share, PLAIN, prims.material)
    return Primitives(prims.kind, prims.center, prims.half, prims.yaw, material, prims.params)


_PLAIN_SALT = 0x51A1  # the plain draw hashes (texture seed, 0) under a seed of its own
