"""Running the shaders of ``materials``: all of a view's shaders together, their noise requests evaluated in one
``NoiseBatch`` per round (``shade_groups``), and the same shaders as plain functions of (pts, face, uv, fp, p) with
``p`` (N or 1, NUM_PARAMS) rows, returning (N,3) (``SHADERS``, for ``render.render``)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from . import scene as S
from .hits import Hits, Params
from .materials import FACADE_GENERATORS, SHADER_GENERATORS, Shader, ShaderGen
from .textures import Fbm, NoiseBatch

__all__ = ["SHADERS", "shade_groups"]


def shade_groups(jobs: Sequence[tuple[Callable[[Hits], ShaderGen], Hits]], batch_extra: Sequence[Fbm] = ()):
    """Run shaders together: ``jobs`` (shader, hits) -> (albedos (3,N) in order, values of ``batch_extra``).

    All noise requests of all shaders (and ``batch_extra``) are evaluated in one ``NoiseBatch`` per round.
    """
    results: list[np.ndarray | None] = [None] * len(jobs)
    pending = []
    for i, (shader, hits) in enumerate(jobs):
        gen = shader(hits)
        try:
            pending.append((i, gen, next(gen)))
        except StopIteration as stop:
            results[i] = stop.value
    extra: list[np.ndarray] = []
    first = True
    while pending or first:
        batch = NoiseBatch()
        handles = [[batch.add(r) for r in requests] for _, _, requests in pending]
        extra_handles = [batch.add(r) for r in batch_extra] if first else []
        values = batch.run()
        if first:
            extra, first = [values[h] for h in extra_handles], False
        still = []
        for (i, gen, _), hs in zip(pending, handles):
            try:
                still.append((i, gen, gen.send([values[h] for h in hs])))
            except StopIteration as stop:
                results[i] = stop.value
        pending = still
    return results, extra


def _as_function(shader: Callable[[Hits], ShaderGen]) -> Shader:
    def shade(pts, face, uv, fp, p):
        hits = Hits(pts, face, uv, fp, Params.from_rows(p))
        return shade_groups([(shader, hits)])[0][0].T

    shade.__doc__ = shader.__doc__
    return shade


def facade(pts, face, uv, fp, p):
    """Plaster, brick or concrete-panel walls with a grid of windows (one glass tone per window); grey roofs."""
    p = np.broadcast_to(p, (len(uv), p.shape[1]))
    out = np.empty((len(uv), 3), np.float32)
    jobs, sels = [], []
    for style in np.unique(p[:, 7]):
        s = np.nonzero(p[:, 7] == style)[0]
        jobs.append(
            (FACADE_GENERATORS[int(style)], Hits(pts[s], face[s], uv[s], fp[s], Params.from_rows(p[s])))
        )
        sels.append(s)
    for s, albedo in zip(sels, shade_groups(jobs)[0]):
        out[s] = albedo.T
    return out


SHADERS: dict[int, Shader] = {m: _as_function(g) for m, g in SHADER_GENERATORS.items()}
SHADERS[S.FACADE] = facade
