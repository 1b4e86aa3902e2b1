"""What keeps a training run's results trustworthy when things go wrong (docs/reliability.md).

- :class:`AtomicCheckpointIO`: every checkpoint write is atomic, so a run killed at any moment (SIGKILL, power
  cut) keeps a loadable ``last.ckpt``.
- :class:`ResumableSampler` / :class:`ResumableDataLoader` / :func:`resume_training_data_exactly`: a run resumed
  mid-epoch sees exactly the batches an uninterrupted run would have seen.
- :class:`RNGStateCheckpoint`: the torch, numpy and python RNG states travel in checkpoints.
- :class:`NonFiniteGuard`: a non-finite loss or gradient skips the update (or stops the run with its state saved)
  and names the loss term that went bad.
- :func:`record_failure` / :class:`SweepSummary`: in a Hydra multirun, a failing job leaves its traceback in
  its own directory and the other jobs go on.
"""

from __future__ import annotations

import logging
import os
import random
import traceback
from collections.abc import Iterator, Mapping
from functools import partial
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from hydra.experimental.callback import Callback as HydraCallback
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.plugins import TorchCheckpointIO
from omegaconf import OmegaConf
from torch.utils.data import DataLoader, DistributedSampler, IterableDataset, RandomSampler, SequentialSampler

log = logging.getLogger(__name__)

__all__ = [
    "AtomicCheckpointIO",
    "LastCheckpoint",
    "NonFiniteError",
    "NonFiniteGuard",
    "RNGStateCheckpoint",
    "ResumableDataLoader",
    "ResumableSampler",
    "SweepSummary",
    "atomic_torch_save",
    "make_resumable",
    "record_failure",
    "resume_training_data_exactly",
]

# ---- atomic checkpoints ------------------------------------------------------------------------------------------


def atomic_torch_save(obj: Any, path: str | os.PathLike) -> None:
    """``torch.save(obj, path)`` that never leaves a partly written file at ``path``.

    The bytes go to ``.<name>.tmp-<pid>`` in the same folder, are flushed and fsync'ed, and the file is then renamed
    onto ``path`` with ``os.replace`` (atomic within one filesystem, POSIX and Windows); the folder is fsync'ed so
    that the rename survives a power cut too. A kill at any moment leaves either the old file or the new one.
    Lightning's own writer is not enough: it stages the bytes in the system temp folder, which is often another
    filesystem, so its final move is a copy that a kill can cut short, and it never fsyncs.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    _remove_stale_temporaries(path)


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # Windows cannot open a folder; its rename is durable enough
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _remove_stale_temporaries(path: Path) -> None:
    """Delete temp files of ``path`` left by writers that were killed (their process is gone)."""
    for tmp in path.parent.glob(f".{path.name}.tmp-*"):
        pid = tmp.name.rsplit("-", 1)[-1]
        if pid.isdigit() and not _process_alive(int(pid)):
            tmp.unlink(missing_ok=True)


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


class LastCheckpoint(ModelCheckpoint):
    """The ``last.ckpt`` writer: every ``every_n_train_steps`` optimiser steps, and always when training ends.

    Lightning's ModelCheckpoint writes the final state at the end of training only if it has written nothing
    before in this process, so a run of 150 steps with checkpoints every 100 would leave step 100's weights in
    last.ckpt (and a resumed run would not); here last.ckpt always holds the final state.
    """

    def on_train_end(self, trainer, pl_module) -> None:
        if self.save_last and not trainer.fast_dev_run and self._last_global_step_saved != trainer.global_step:
            self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))
        super().on_train_end(trainer, pl_module)


class AtomicCheckpointIO(TorchCheckpointIO):
    """Lightning CheckpointIO plugin that writes checkpoints with :func:`atomic_torch_save`.

    A plugin rather than a ModelCheckpoint subclass because every write goes through it: ``last.ckpt``, the best
    checkpoint, ``trainer.save_checkpoint`` (the non-finite guard's stop checkpoint) and user callbacks. Under DDP
    the strategy calls it on global rank 0 only. Paths with a URL scheme (``s3://``...) go to Lightning's writer.
    Configured in ``conf/trainer/cpu.yaml`` (``trainer.plugins``), inherited by the other trainer presets.
    """

    def save_checkpoint(self, checkpoint: dict[str, Any], path, storage_options: Any | None = None) -> None:
        if "://" in str(path):
            return super().save_checkpoint(checkpoint, path, storage_options)
        if storage_options is not None:
            raise TypeError(f"{type(self).__name__} takes no storage_options, got {storage_options!r}")
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        atomic_torch_save(checkpoint, path)


# ---- exact mid-epoch resume --------------------------------------------------------------------------------------


class ResumableSampler(DistributedSampler):
    """An epoch's order as a pure function of ``(seed, epoch)``, sharded over ``num_replicas`` ranks, that can start
    part-way into an epoch.

    The order is DistributedSampler's (``randperm`` seeded with ``seed + epoch``). Lightning calls ``set_epoch`` at
    each epoch start and leaves a DistributedSampler in place under DDP, so an uninterrupted run and a resumed one
    draw the same order for the same epoch, whatever happened in the epochs before. ``start``: how many of this
    rank's indices the next pass skips (then it is reset to 0); :class:`ResumableDataLoader` sets it on resume.
    """

    def __init__(self, dataset, shuffle: bool = True, seed: int = 0, num_replicas: int = 1, rank: int = 0,
                 drop_last: bool = False) -> None:
        super().__init__(dataset, num_replicas=num_replicas, rank=rank, shuffle=shuffle, seed=int(seed) % 2**62,
                         drop_last=drop_last)
        self.start = 0

    def __iter__(self) -> Iterator[int]:
        indices = list(super().__iter__())
        start, self.start = self.start, 0
        return iter(indices[start:])


class ResumableDataLoader(DataLoader):
    """A DataLoader whose place in the epoch is saved in checkpoints and restored on resume.

    Lightning saves ``state_dict()`` of a stateful training loader in each checkpoint (``loops.fit_loop.
    state_dict.combined_loader``) and hands it to ``load_state_dict`` before iterating again. The state is the epoch
    and the number of batches handed out in it; on resume the sampler skips that many batches' worth of indices
    (nothing is loaded for them) and the epoch goes on with the next batch. Lightning fetches a sized loader's
    batches one at a time, so at a checkpoint the count equals the batches trained on in this epoch.
    Resumable with ``sampler=ResumableSampler(...)`` and a ``batch_size``; with another sampler (Lightning puts a
    SequentialSampler in for ``overfit_batches``) it is a plain DataLoader with an empty state.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._batches_done = 0  # batches handed out in the current epoch
        self._resume_at = 0  # batches the next pass starts after (set by load_state_dict)

    @property
    def resumable(self) -> bool:
        return isinstance(self.sampler, ResumableSampler) and self.batch_size is not None

    def __iter__(self):
        # A generator: nothing, not even the sampler's order, is computed before the first batch is asked for,
        # which is after Lightning's set_epoch for the epoch.
        self._batches_done, self._resume_at = self._resume_at, 0
        for batch in super().__iter__():
            self._batches_done += 1
            yield batch

    def state_dict(self) -> dict[str, int]:
        if not self.resumable:
            return {}
        return {"epoch": int(self.sampler.epoch), "batches": int(self._batches_done), "num_batches": len(self),
                "seed": int(self.sampler.seed)}

    def load_state_dict(self, state: Mapping[str, int]) -> None:
        if not state or not self.resumable:
            return
        batches, num_batches = int(state["batches"]), int(state.get("num_batches", len(self)))
        if num_batches != len(self):
            log.warning("the training set has changed since the checkpoint (%d batches per epoch then, %d now): "
                        "the resumed epoch starts from its first batch", num_batches, len(self))
            return
        if batches >= len(self):  # the epoch was complete: Lightning starts the next one from its beginning
            return
        self.sampler.set_epoch(int(state["epoch"]))  # Lightning sets the same epoch again at the epoch start
        self.sampler.start = batches * self.batch_size
        self._resume_at = batches


def _why_not_resumable(loader: Any) -> str | None:
    if type(loader) is not DataLoader:
        return f"it is a {type(loader).__name__}, not a plain torch DataLoader"
    if isinstance(loader.dataset, IterableDataset):
        return "its dataset is iterable-style"
    if loader.batch_size is None:
        return "it has a custom batch_sampler"
    sampler = loader.sampler
    if isinstance(sampler, RandomSampler):
        if sampler.replacement or sampler.num_samples != len(loader.dataset):
            return "its RandomSampler draws with replacement or a different number of samples"
        return None
    if isinstance(sampler, SequentialSampler):
        return None
    return f"it has a custom sampler ({type(sampler).__name__})"


def make_resumable(loader: Any, seed: int = 0, num_replicas: int = 1, rank: int = 0) -> Any:
    """The same loader as a :class:`ResumableDataLoader` (same dataset, batching, workers and collate function).

    A shuffled loader keeps its shuffling with the seed of its sampler's generator (else ``seed``); a loader that
    cannot be converted (custom sampler, iterable dataset, DataLoader subclass) is returned as it is, with a warning
    that a resume in the middle of an epoch will restart that epoch's order.
    """
    if isinstance(loader, ResumableDataLoader):
        return loader
    reason = _why_not_resumable(loader)
    if reason is not None:
        log.warning("the training DataLoader is kept as it is because %s: a run resumed in the middle of an epoch "
                    "will not continue that epoch's data order (give it a ResumableSampler to fix this)", reason)
        return loader
    shuffle = isinstance(loader.sampler, RandomSampler)
    if shuffle and loader.sampler.generator is not None:
        seed = loader.sampler.generator.initial_seed()
    sampler = ResumableSampler(loader.dataset, shuffle=shuffle, seed=seed, num_replicas=num_replicas, rank=rank)
    # A private generator for the workers' base seed, so that making an iterator never draws from torch's global
    # RNG (a resumed run makes its first one at another point of that stream than an uninterrupted run).
    generator = loader.generator if loader.generator is not None else torch.Generator().manual_seed(int(seed))
    return ResumableDataLoader(
        loader.dataset, batch_size=loader.batch_size, sampler=sampler, num_workers=loader.num_workers,
        collate_fn=loader.collate_fn, pin_memory=loader.pin_memory, drop_last=loader.drop_last,
        timeout=loader.timeout, worker_init_fn=loader.worker_init_fn,
        multiprocessing_context=loader.multiprocessing_context, generator=generator,
        prefetch_factor=loader.prefetch_factor, persistent_workers=loader.persistent_workers,
        pin_memory_device=loader.pin_memory_device, in_order=loader.in_order,
    )


def resume_training_data_exactly(datamodule: L.LightningDataModule, seed: int = 0) -> None:
    """Make ``datamodule.train_dataloader()`` return a :class:`ResumableDataLoader` (via :func:`make_resumable`).

    Works for any datamodule whose training loader is a plain DataLoader with a random or sequential sampler; the
    shards follow the trainer's world size and rank (DDP).
    """
    # A partial of a module-level function, not a closure: ddp_spawn pickles the datamodule.
    datamodule.train_dataloader = partial(_resumable_train_dataloader, datamodule, datamodule.train_dataloader, seed)


def _resumable_train_dataloader(datamodule: L.LightningDataModule, original, seed: int):
    trainer = datamodule.trainer
    replicas, rank = (trainer.world_size, trainer.global_rank) if trainer is not None else (1, 0)
    return make_resumable(original(), seed=seed, num_replicas=replicas, rank=rank)


class RNGStateCheckpoint(L.Callback):
    """Save torch (CPU and CUDA), numpy and python RNG states in checkpoints; restore them on resume.

    Lightning restores model, optimiser, scheduler and loop states but not the global RNGs, so without this a
    resumed run's random draws (dropout, random augmentation in the main process) differ from an uninterrupted
    run's. Stored as tensors and plain numbers, so a checkpoint still loads with ``weights_only=True``. Under DDP
    the checkpoint holds rank 0's states and every rank gets them back.
    """

    def state_dict(self) -> dict[str, Any]:
        name, keys, pos, has_gauss, cached = np.random.get_state()
        state = {
            "torch": torch.get_rng_state(),
            "python": random.getstate(),
            "numpy": {"name": name, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                      "has_gauss": int(has_gauss), "cached_gaussian": float(cached)},
        }
        if torch.cuda.is_available():
            state["cuda"] = torch.cuda.get_rng_state_all()
        return state

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        torch.set_rng_state(state["torch"])
        version, internal, gauss_next = state["python"]
        random.setstate((version, tuple(internal), gauss_next))
        n = state["numpy"]
        np.random.set_state((n["name"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"],
                             n["cached_gaussian"]))
        cuda = state.get("cuda")
        if cuda is not None and torch.cuda.is_available() and len(cuda) == torch.cuda.device_count():
            torch.cuda.set_rng_state_all(cuda)


# ---- non-finite guard --------------------------------------------------------------------------------------------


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


# ---- sweeps ------------------------------------------------------------------------------------------------------

FAILED_FILE = "failed.txt"


def record_failure(job_dir: str | os.PathLike, error: BaseException) -> Path | None:
    """Write ``error``'s message and traceback to ``<job_dir>/failed.txt``; the path, or None if it cannot be written."""
    path = Path(job_dir) / FAILED_FILE
    text = f"{type(error).__name__}: {error}\n\n" + "".join(traceback.format_exception(error))
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    except OSError as err:
        log.error("cannot record the failure in %s: %s", path, err)
        return None
    return path


class SweepSummary(HydraCallback):
    """Hydra callback: at the end of a multirun, write ``<sweep dir>/sweep_summary.yaml`` (each job's
    ``optimized_metric``, from its metrics.yaml, or ``failed: <message>``) and log the failed jobs, so that a sweep
    that finished with failures says so. Reads the job directories, so it works with any launcher."""

    #: failed jobs of the last multirun of this process; ``python -m selfsup_geo.train`` exits 1 when there were any
    failed_jobs: int = 0

    def on_multirun_end(self, config, **kwargs: Any) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        metric = config.get("optimized_metric")
        summary: dict[str, Any] = {}
        for job in sorted(p for p in sweep_dir.iterdir() if p.is_dir() and (p / ".hydra").is_dir()):
            if (job / FAILED_FILE).is_file():
                summary[job.name] = "failed: " + (job / FAILED_FILE).read_text().splitlines()[0]
            elif (job / "metrics.yaml").is_file():
                value = OmegaConf.load(job / "metrics.yaml").get(metric)
                summary[job.name] = None if value is None else float(value)
            else:
                summary[job.name] = "no result (killed?)"
        (sweep_dir / "sweep_summary.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(summary)))
        failed = {k: v for k, v in summary.items() if isinstance(v, str)}
        SweepSummary.failed_jobs = len(failed)
        if failed:
            log.error("%d of %d jobs of the sweep failed (tracebacks in <job dir>/%s):\n  %s", len(failed),
                      len(summary), FAILED_FILE, "\n  ".join(f"{k}: {v}" for k, v in failed.items()))
