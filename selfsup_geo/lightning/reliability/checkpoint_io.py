"""Atomic checkpoint writes: a run killed at any moment (SIGKILL, power cut) keeps a loadable ``last.ckpt``
(docs/reliability.md).

- :func:`atomic_torch_save`: ``torch.save`` through a temp file, fsync and ``os.replace``.
- :class:`AtomicCheckpointIO`: the Lightning CheckpointIO plugin that sends every checkpoint write through it.
- :class:`LastCheckpoint`: the ``last.ckpt`` writer, which also writes the final state when training ends.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.plugins import TorchCheckpointIO

__all__ = ["AtomicCheckpointIO", "LastCheckpoint", "atomic_torch_save"]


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
