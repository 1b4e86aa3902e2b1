"""The non-finite guard: a non-finite loss or gradient skips the update (or stops the run with its state saved)
and names the loss term that went bad (docs/reliability.md)."""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import lightning as L
import torch

log = logging.getLogger(__name__)

__all__ = ["NonFiniteError", "NonFiniteGuard"]


class NonFiniteError(RuntimeError):
    """Training met a non-finite loss or gradient and stopped (``nonfinite.action=stop``, or too many skips in a
    row); the message names the terms and the checkpoint that holds the state from before the bad step."""


def _finite(x: torch.Tensor) -> bool:
    return bool(torch.isfinite(x).all())


class NonFiniteGuard(L.Callback):
    """Detect a non-finite loss or gradient before the optimiser applies it, name the term, skip or stop.

    Runs in ``on_before_optimizer_step``, after backward (and, under DDP, after the gradient all-reduce, which
    spreads a NaN to every rank, so all ranks decide alike; the decision is also reduced across ranks). A bad step
    sets every gradient to None, so the optimiser leaves those weights and its own state (Adam moments, step count)
    untouched, and puts back the buffers (BatchNorm statistics) from before the step's forward pass: the batch
    leaves no trace except the step counter and the learning-rate schedule, which count it.

    The term is named from the module's detached loss (``last_train_output``, a CompositeOutput set by
    ``SelfSupGeoModule.training_step``): terms whose value is non-finite. When the loss is finite but a gradient is
    not, the batch is run again and each term back-propagated alone to find the one whose gradient is bad.

    Args:
        action: ``"skip"`` (count it, log a warning, go on) or ``"stop"`` (save a checkpoint and raise
            :class:`NonFiniteError`).
        max_consecutive_skips: with ``skip``, stop as with ``stop`` after this many bad steps in a row.
        dirpath: folder of the stop checkpoint ``nonfinite-step<N>.ckpt`` (default: the trainer's root dir).
        check_gradients: also check gradients (off under fp16 mixed precision, whose GradScaler already skips
            steps with overflowing gradients on purpose).

    Logged: ``train/nonfinite_skipped``, the number of bad steps so far (also kept in checkpoints).
    """

    def __init__(self, action: str = "skip", max_consecutive_skips: int = 20, dirpath: str | None = None,
                 check_gradients: bool = True) -> None:
        if action not in ("skip", "stop"):
            raise ValueError(f"nonfinite.action must be 'skip' or 'stop', got {action!r}")
        if isinstance(max_consecutive_skips, bool) or not isinstance(max_consecutive_skips, int) \
                or max_consecutive_skips < 1:
            raise ValueError(f"nonfinite.max_consecutive_skips must be a positive integer, got "
                             f"{max_consecutive_skips!r}")
        self.action, self.max_consecutive_skips = action, max_consecutive_skips
        self.dirpath, self.check_gradients = dirpath, check_gradients
        self.skipped = 0
        self.consecutive = 0
        self.last_problem: str | None = None
        self._stop_reason: str | None = None
        self._batch: Any = None
        self._buffers: list[torch.Tensor] = []

    # The count survives a resume.
    def state_dict(self) -> dict[str, int]:
        return {"skipped": self.skipped, "consecutive": self.consecutive}

    def load_state_dict(self, state: Mapping[str, int]) -> None:
        self.skipped, self.consecutive = int(state["skipped"]), int(state["consecutive"])

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        self._batch = batch
        self._buffers = [b.detach().clone() for b in pl_module.buffers()]

    def on_before_optimizer_step(self, trainer, pl_module, optimizer) -> None:
        output = getattr(pl_module, "last_train_output", None)
        loss_bad = output is not None and not _finite(output.total)
        grads = [p.grad for p in pl_module.parameters() if p.grad is not None]
        grad_bad = self._check_gradients(trainer) and bool(grads) and \
            not bool(torch.stack([torch.isfinite(g).all() for g in grads]).all())
        reduce = trainer.strategy.reduce_boolean_decision
        if not reduce(bool(loss_bad or grad_bad), all=False):
            self.consecutive = 0
            return
        # Every rank takes the same branch of _describe (the gradient search runs collectives under SyncBatchNorm).
        problem = self._describe(trainer, pl_module, output, loss_bad, reduce(bool(loss_bad), all=False), grad_bad)
        for p in pl_module.parameters():
            p.grad = None  # optimisers skip parameters without a gradient: no update, no state change
        with torch.no_grad():
            for buffer, saved in zip(pl_module.buffers(), self._buffers):
                buffer.copy_(saved)
        self.skipped += 1
        self.consecutive += 1
        self.last_problem = problem
        if self.action == "stop":
            self._stop_reason = problem
        elif self.consecutive >= self.max_consecutive_skips:
            self._stop_reason = (f"{self.consecutive} non-finite steps in a row (nonfinite.max_consecutive_skips="
                                 f"{self.max_consecutive_skips}); the last: {problem}")
        else:
            log.warning("skipped the update of %s (%d non-finite step(s) skipped so far)", problem, self.skipped)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        pl_module.log("train/nonfinite_skipped", float(self.skipped), on_step=True, on_epoch=False, batch_size=1)
        if self._stop_reason is None:
            return
        reason, self._stop_reason = self._stop_reason, None
        folder = Path(self.dirpath or trainer.default_root_dir)
        path = folder / f"nonfinite-step{trainer.global_step:07d}.ckpt"  # global_step: the bad step counted
        trainer.save_checkpoint(path)
        raise NonFiniteError(f"{reason}. The update was not applied; the state before it is saved in {path} "
                             f"(resume with ckpt_path={path})")

    def _check_gradients(self, trainer) -> bool:
        scaler = getattr(trainer.precision_plugin, "scaler", None)
        return self.check_gradients and scaler is None

    def _describe(self, trainer, pl_module, output, loss_bad: bool, loss_bad_anywhere: bool, grad_bad: bool) -> str:
        # Steps counted from 1, as in checkpoints: step N leaves global_step == N.
        where = (f"step {trainer.global_step + 1} (epoch {trainer.current_epoch}, "
                 f"batch {trainer.fit_loop.epoch_loop.batch_idx})")
        if output is None:
            return f"{where}: non-finite {'loss' if loss_bad else 'gradient'}"
        values = ", ".join(f"{k}={float(v):.4g}" for k, v in output.raw.items())
        if loss_bad:
            bad = [k for k, v in output.raw.items() if not _finite(v)]
            if bad:
                return f"{where}: non-finite loss term(s) {', '.join(map(repr, bad))} (raw values: {values})"
            return f"{where}: non-finite total loss {float(output.total):.4g} although every term is finite " \
                   f"(raw values: {values}; check the weights)"
        if loss_bad_anywhere or not grad_bad:
            return f"{where}: non-finite loss or gradient on another rank (raw values here: {values})"
        bad = self._terms_with_bad_gradients(trainer, pl_module)
        if bad:
            return f"{where}: finite loss but non-finite gradient of term(s) {', '.join(map(repr, bad))} " \
                   f"(raw values: {values})"
        return f"{where}: finite loss but non-finite gradient; no single term reproduces it (raw values: {values})"

    def _terms_with_bad_gradients(self, trainer, pl_module) -> list[str]:
        """Run the step's batch again and back-propagate each term alone: the names of those with a bad gradient."""
        if self._batch is None or not hasattr(pl_module, "compute_loss"):
            return []
        params = [p for p in pl_module.parameters() if p.requires_grad]
        bad = []
        with torch.enable_grad(), trainer.precision_plugin.train_step_context():
            out = pl_module.compute_loss(self._batch, pl_module.predict_geometry(self._batch))
            for name, value in out.raw.items():
                if not value.requires_grad:
                    continue
                grads = torch.autograd.grad(value, params, retain_graph=True, allow_unused=True)
                if any(g is not None and not _finite(g) for g in grads):
                    bad.append(name)
        return bad
