"""CompositeLoss: a weighted sum of loss terms chosen by name from a (Hydra) config.

    L = l1 L_P + l2 L_DN + l3 L_N + l4 L_NS + l5 L_DC + l6 L_NC   (paper Eq. "final_loss")
"""

from __future__ import annotations

import inspect
import math
import warnings
from collections.abc import Mapping
from typing import Any

import torch
from hydra.utils import get_class
from omegaconf import DictConfig, ListConfig, OmegaConf
from torch import nn

from ..geometry.memo import shared_geometry
from .base import LossTerm, TermOutput, available_terms
from .output import CompositeOutput, TermMaps

__all__ = ["CompositeLoss", "CompositeOutput", "LossConfigError", "TermMaps"]


class LossConfigError(ValueError):
    """A loss config names an unknown term or option, or gives a bad weight."""


def _options(cls: type) -> dict[str, inspect.Parameter]:
    params = inspect.signature(cls.__init__).parameters
    return {k: p for k, p in params.items() if k != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}


def _check_weight(name: str, weight: Any) -> float:
    if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not math.isfinite(weight) or weight < 0:
        raise LossConfigError(f"loss term {name!r}: weight must be a finite number >= 0, got {weight!r} "
                              f"({type(weight).__name__}); set it with loss.terms.{name}.weight=<number>")
    return float(weight)


def _resolve_class(name: str, spec: dict) -> type[LossTerm]:
    target = spec.pop("_target_", None)
    if target is not None:
        try:
            cls = get_class(target)
        except Exception as err:  # hydra raises ImportError or ValueError depending on the failure
            raise LossConfigError(f"loss term {name!r}: cannot import _target_ {target!r}: {err}") from err
        if not (isinstance(cls, type) and issubclass(cls, LossTerm)):
            raise LossConfigError(f"loss term {name!r}: _target_ {target!r} is not a LossTerm subclass")
        return cls
    key = spec.pop("term", name)
    registry = available_terms()
    if key not in registry:
        raise LossConfigError(f"unknown loss term {key!r}; available terms: {', '.join(registry)} "
                              "(or give `_target_: package.module.Class` for your own LossTerm)")
    return registry[key]


def _inputs_of(term: LossTerm) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Names the term's forward takes: (required, optional)."""
    params = inspect.signature(term.forward).parameters.values()
    named = [p for p in params if p.kind == p.KEYWORD_ONLY or p.kind == p.POSITIONAL_OR_KEYWORD]
    required = tuple(p.name for p in named if p.default is p.empty)
    optional = tuple(p.name for p in named if p.default is not p.empty)
    return required, optional


class CompositeLoss(nn.Module):
    """The total loss: named terms, each with a weight and its own options.

    Args:
        terms: mapping ``name -> {weight: float, <options of the term>}``. The term class is the registered
            term called ``name``, or ``term: <registered name>`` (to use one class twice under two names), or
            ``_target_: package.module.Class`` for a LossTerm of your own. A list of such mappings, each with a
            ``name`` key, is accepted too. ``enabled: false`` drops a term (handy in sweeps).

    Example (conf/loss/full.yaml)::

        _target_: selfsup_geo.losses.CompositeLoss
        _recursive_: false
        terms:
          photometric: {weight: 1.0}
          depth_normal: {weight: 13.0, alpha: 1.0, beta: 1.0}

    ``forward(inputs)`` takes one dict with the batch and the predictions (``image``, ``inv_depth``, ``K``,
    ...) and gives each term the entries its ``forward`` names.

    compile: evaluate the terms with ``torch.compile`` (inductor, static shapes: one graph per input size, so
        four for the 4-level loss pyramid) while gradients are on; with them off (validation, test) the terms
        run eagerly. The first call at each input signature runs the compiled forward and backward once on
        copies of the inputs, so that a compiler failure (the backward is compiled at its first use) shows up
        there: the loss then warns once and runs eagerly from then on. Off by default: compiling takes minutes
        on a CPU, and the compiled graphs of the plain formulas are slower there than the eager loss with its
        written-out gradients (1.55x at 128x416, 2026-12-25); from a config, ``+loss.compile=true``.
        docs/benchmarks.md, "torch.compile of the loss".
    """

    def __init__(self, terms: Mapping[str, Mapping[str, Any]] | list, compile: bool = False):
        super().__init__()
        if isinstance(terms, (DictConfig, ListConfig)):
            terms = OmegaConf.to_container(terms, resolve=True)
        if isinstance(terms, list):
            terms = self._from_list(terms)
        if not isinstance(terms, Mapping) or not terms:
            raise LossConfigError(f"loss `terms` must be a non-empty mapping name -> options, got {terms!r}")
        self.terms = nn.ModuleDict()
        self.weights: dict[str, float] = {}
        for name, spec in terms.items():
            spec = dict(spec or {})
            if not spec.pop("enabled", True):
                continue
            if "weight" not in spec:
                raise LossConfigError(f"loss term {name!r} has no `weight`")
            weight = _check_weight(name, spec.pop("weight"))
            cls = _resolve_class(name, spec)
            options = _options(cls)
            unknown = sorted(set(spec) - set(options))
            if unknown:
                raise LossConfigError(f"loss term {name!r} ({cls.__name__}): unknown option(s) {unknown}; "
                                      f"options are: weight, {', '.join(options) or '(none)'}")
            self.terms[name] = cls(**spec)
            self.weights[name] = weight
        if not self.terms:
            raise LossConfigError("every loss term is disabled; enable at least one")
        if not any(self.weights.values()):
            # A zero total has zero gradients: training would run and learn nothing.
            raise LossConfigError(f"every loss weight is 0 ({', '.join(self.weights)}): the loss could not train "
                                  "anything; give one term a positive weight (drop terms with `enabled: false`)")
        self._inputs = {name: _inputs_of(term) for name, term in self.terms.items()}
        self.use_compile = bool(compile)  # (``self.compile`` is nn.Module's method)
        self._compiled = None  # torch.compile of _compute, made at first use
        self._compile_failed = False
        self._compile_checked: set = set()  # input signatures whose compiled forward and backward have run

    @staticmethod
    def _from_list(items: list) -> dict:
        out = {}
        for item in items:
            item = dict(item)
            if "name" not in item:
                raise LossConfigError(f"each loss term in a list needs a `name`, got {item!r}")
            out[item.pop("name")] = item
        return out

    @property
    def required_inputs(self) -> set[str]:
        """Every input name some term needs: lets a model skip predictions that no term uses."""
        names: set[str] = set()
        for term in self.terms.values():
            names |= term.needs()
        return names

    def forward(self, inputs: Mapping[str, torch.Tensor]) -> CompositeOutput:
        """Evaluate every term on ``inputs`` and add them up with their weights.

        The terms run in one :func:`~selfsup_geo.geometry.memo.shared_geometry` scope: geometry that several of
        them derive from the same inputs (depth, back-projected points, the warp to the previous frame, edge
        weights) is computed once.
        """
        with shared_geometry():
            if self.use_compile and not self._compile_failed and torch.is_grad_enabled():
                return self._evaluate_compiled(inputs)
            return self._evaluate(inputs)

    def _evaluate(self, inputs: Mapping[str, torch.Tensor]) -> CompositeOutput:
        self._check_inputs(inputs)
        total, weighted, raw, maps = self._compute(inputs)
        return CompositeOutput(total, weighted, raw, TermMaps(maps))

    def _check_inputs(self, inputs: Mapping[str, torch.Tensor]) -> None:
        for name in self.terms:
            missing = [k for k in self._inputs[name][0] if k not in inputs]
            if missing:
                hint = "".join(
                    f" (data.{option}=true delivers the {what})"
                    for what, option, needed in (
                        ("right images of previous frames", "prev_stereo",
                         lambda k: k.startswith("image_prev") and k.endswith("_stereo")),
                        ("synthetic world's depth and normals of previous frames", "prev_ground_truth",
                         lambda k: k.startswith(("depth_gt_prev", "normals_gt_prev"))),
                        ("training split's depth and normals at t; KITTI's: its velodyne depth",
                         "train_ground_truth", lambda k: k in ("depth_gt", "normals_gt")),
                    )
                    if any(needed(k) for k in missing)
                )
                raise KeyError(f"loss term {name!r} needs {missing}, which the inputs lack "
                               f"(inputs have: {', '.join(sorted(inputs))}){hint}")

    def _compute(self, inputs: Mapping[str, torch.Tensor]):
        """(total, weighted, raw, maps) of inputs that have every required key; what ``compile`` compiles."""
        weighted_terms, raw, maps = {}, {}, {}
        for name, term in self.terms.items():
            required, optional = self._inputs[name]
            kwargs = {k: inputs[k] for k in (*required, *optional) if k in inputs}
            result = term(**kwargs)
            if not isinstance(result, TermOutput):
                result = TermOutput(result)
            raw[name], weighted_terms[name] = result.loss, self.weights[name] * result.loss
            if result[1] is not None:  # the map or the function that makes it (TermOutput)
                # A compiled graph returns tensors, not functions: there the maps are made as the graph runs.
                maps[name] = result.map if torch.compiler.is_compiling() else result[1]
        total = torch.stack(list(weighted_terms.values())).sum()
        return total, weighted_terms, raw, maps

    def _evaluate_compiled(self, inputs: Mapping[str, torch.Tensor]) -> CompositeOutput:
        self._check_inputs(inputs)
        signature = _signature(inputs)
        if signature not in self._compile_checked:
            try:
                if self._compiled is None:
                    self._compiled = torch.compile(self._compute, dynamic=False)
                self._trial(inputs)
            except Exception as err:  # noqa: BLE001 - any compiler failure means: run eagerly
                out = self._evaluate(inputs)  # an error of the inputs themselves raises here, as without compile
                self._compile_failed = True
                first_line = (str(err).strip().splitlines() or [""])[0][:300]
                warnings.warn(f"CompositeLoss(compile=True): torch.compile of the loss failed at input size "
                              f"{_size_of(inputs)} ({type(err).__name__}: {first_line}); the loss runs eagerly "
                              "from now on", RuntimeWarning, stacklevel=3)
                return out
            self._compile_checked.add(signature)
        total, weighted, raw, maps = self._compiled(inputs)
        return CompositeOutput(total, weighted, raw, TermMaps(maps))

    def _trial(self, inputs: Mapping[str, torch.Tensor]) -> None:
        """Compile for these inputs and run forward and backward once, on copies (nothing reaches the inputs)."""
        copies = {k: v.detach().clone().requires_grad_(v.requires_grad) if torch.is_tensor(v) else v
                  for k, v in inputs.items()}
        total = self._compiled(copies)[0]
        leaves = [v for v in copies.values() if torch.is_tensor(v) and v.requires_grad]
        if total.requires_grad and leaves:
            torch.autograd.grad(total, leaves, allow_unused=True)

    def __getstate__(self) -> dict:
        state = super().__getstate__()
        state = dict(state)
        # A compiled function does not pickle; it is made (and tried) again at first use.
        state["_compiled"], state["_compile_checked"] = None, set()
        return state

    def extra_repr(self) -> str:
        text = ", ".join(f"{k}={w:g}" for k, w in self.weights.items())
        return text + ", compile=True" if self.use_compile else text


def _signature(inputs: Mapping[str, Any]) -> tuple:
    """What the compiled graph depends on: each input's shape, strides, dtype, device and requires_grad."""
    return tuple(sorted((k, (tuple(v.shape), v.stride(), v.dtype, v.device, v.requires_grad) if torch.is_tensor(v)
                         else type(v).__name__) for k, v in inputs.items()))


def _size_of(inputs: Mapping[str, Any]) -> str:
    x = next((v for v in inputs.values() if torch.is_tensor(v) and v.dim() == 4), None)
    return "x".join(map(str, x.shape[-2:])) if x is not None else "?"
