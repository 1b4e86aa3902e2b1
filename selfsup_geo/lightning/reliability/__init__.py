"""What keeps a training run's results trustworthy when things go wrong (docs/reliability.md), one module per
concern:

- :mod:`.checkpoint_io`: :class:`AtomicCheckpointIO`: every checkpoint write is atomic, so a run killed at any
  moment (SIGKILL, power cut) keeps a loadable ``last.ckpt``; :class:`LastCheckpoint` also writes it at the end.
- :mod:`.resume`: :class:`ResumableSampler` / :class:`ResumableDataLoader` / :func:`resume_training_data_exactly`:
  a run resumed mid-epoch sees exactly the batches an uninterrupted run would have seen;
  :class:`RNGStateCheckpoint`: the torch, numpy and python RNG states travel in checkpoints.
- :mod:`.nonfinite`: :class:`NonFiniteGuard`: a non-finite loss or gradient skips the update (or stops the run
  with its state saved) and names the loss term that went bad.
- :mod:`.sweep`: :func:`record_failure` / :class:`SweepSummary`: in a Hydra multirun, a failing job leaves its
  traceback in its own directory and the other jobs go on.

Every name is importable from here (``selfsup_geo.lightning.reliability.AtomicCheckpointIO`` in the configs).
"""

from .checkpoint_io import AtomicCheckpointIO, LastCheckpoint, atomic_torch_save
from .nonfinite import NonFiniteError, NonFiniteGuard
from .resume import (
    ResumableDataLoader,
    ResumableSampler,
    RNGStateCheckpoint,
    make_resumable,
    resume_training_data_exactly,
)
from .sweep import FAILED_FILE as FAILED_FILE  # outside __all__, as before the split
from .sweep import SweepSummary, is_multirun, overwrites_a_finished_job, record_failure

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
    "is_multirun",
    "make_resumable",
    "overwrites_a_finished_job",
    "record_failure",
    "resume_training_data_exactly",
]
