"""Share geometry between loss terms: inside :func:`shared_geometry`, a function decorated with
:func:`memoized` computes each distinct call once.

The six terms of the paper's loss need the same intermediate quantities: the depth of the predicted inverse
depth, its back-projected points, where they land in the previous frame (L_P's temporal half, L_DC and L_NC all
warp with ``p'' = K T_{t->t-1} D(p) K^-1 p``), the inverse of the predicted pose. Each term stays written on its
own, from the paper's equation, and :class:`~selfsup_geo.losses.CompositeLoss` evaluates them inside one
``shared_geometry()`` scope, so the second and third term asking for ``p''`` get the first one's tensor.
Autograd is unaffected: a shared tensor is one node of the graph with several consumers, and its gradient is the
sum of theirs, exactly as if each term had computed its own copy.

Calls are told apart by the identity and version counter of their tensor arguments (an in-place change of an
argument makes a new entry) and by the value of the others. The scope keeps every argument alive, so an identity
cannot be reused within it; leaving the scope drops everything. Outside a scope the functions run as usual, and
so they do while ``torch.compile`` traces them (``CompositeLoss(compile=True)``): the compiled graph shares
repeated subexpressions itself.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any, TypeVar

import torch

__all__ = ["memoized", "shared_geometry"]

F = TypeVar("F", bound=Callable[..., Any])

# None: no scope; a dict: the active scope's cache; False: a scope with sharing switched off.
_CACHE: ContextVar[dict | bool | None] = ContextVar("selfsup_geo_shared_geometry", default=None)


@contextmanager
def shared_geometry(enabled: bool = True) -> Iterator[None]:
    """Scope within which :func:`memoized` functions compute each distinct call once.

    Nested scopes share the outermost one's cache. ``enabled=False`` opens a scope in which nothing is shared,
    nested scopes included (to time or debug the terms as if each computed its own geometry).
    """
    current = _CACHE.get()
    if current is not None:  # inside a scope already (sharing or not): it decides
        yield
        return
    cache: dict | bool = {} if enabled else False
    token = _CACHE.set(cache)
    try:
        yield
    finally:
        _CACHE.reset(token)
        if enabled:
            cache.clear()


def _key_of(value: Any) -> Any:
    if isinstance(value, torch.Tensor):
        # Inference-mode tensors (validation) have no version counter; nothing modifies a loss input in place.
        return ("tensor", id(value), -1 if value.is_inference() else value._version)
    if isinstance(value, (tuple, list)):
        return (type(value).__name__, *map(_key_of, value))
    return value


def memoized(fn: F) -> F:
    """Decorator: inside :func:`shared_geometry`, return the stored result of an identical earlier call.

    Only for pure functions of their arguments whose results nobody modifies in place.
    """

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        if torch.compiler.is_compiling():
            # Being traced by torch.compile: the cache (keyed by tensor identities) cannot be part of a graph, and
            # the compiled graph computes a repeated subexpression once by itself (common-subexpression elimination).
            return fn(*args, **kwargs)
        cache = _CACHE.get()
        if not isinstance(cache, dict):  # no scope, or a scope with sharing off
            return fn(*args, **kwargs)
        key = (fn.__qualname__, tuple(map(_key_of, args)), tuple((k, _key_of(v)) for k, v in sorted(kwargs.items())),
               torch.is_grad_enabled())
        hit = cache.get(key)
        if hit is None:
            # Keep the arguments with the result: while they live, no other tensor can take their ids.
            hit = cache[key] = (fn(*args, **kwargs), args, kwargs)
        return hit[0]

    return wrapper  # type: ignore[return-value]
