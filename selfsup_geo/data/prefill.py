"""Filling a dataset's render cache before a stage reads it, with every core, instead of beside the step.

On a CPU machine the DataLoader workers that render a first pass share the cores with the training step, whose
OpenMP threads then wait for each other whenever a worker holds one of their cores: on two cores the step's forward
took twice as long while the workers rendered the test split (docs/benchmarks.md, "The main job"). Rendering the
samples a stage will read first, in a pool of processes with nothing else running, and then reading them from the
cache costs the rendering's CPU once and takes it off the step. The samples are pure functions of their index, so
what the stage reads is bit for bit what it would have rendered itself.

A dataset takes part by having ``missing_from_cache(indices) -> list[int]`` (the indices without an entry) and
``fill_cache(index) -> None`` (render and store one). :func:`fill_cache` runs them; :func:`upcoming_indices` says
which indices a training loader will read in its next batches, from a copy of its sampler (the loader itself, its
sampler's epoch and its resume position are left as they are).
"""

from __future__ import annotations

import copy
import logging
import os
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler, RandomSampler, SequentialSampler

from .checks import non_negative_int

log = logging.getLogger(__name__)

__all__ = ["FillReport", "fill_cache", "supports_prefill", "upcoming_indices", "usable_cpus"]


def supports_prefill(dataset: object) -> bool:
    """Whether ``dataset`` has a render cache that :func:`fill_cache` can fill (``cache`` set, both methods)."""
    return (getattr(dataset, "cache", None) is not None and callable(getattr(dataset, "missing_from_cache", None))
            and callable(getattr(dataset, "fill_cache", None)))


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class FillReport:
    """What :func:`fill_cache` did: entries rendered, entries already there, processes used, seconds taken."""

    rendered: int
    cached: int
    processes: int
    seconds: float


class _Fill(Dataset):
    """Item ``k`` renders and stores ``items[k]``, a (dataset, index) pair; returns nothing worth sending back."""

    def __init__(self, items: Sequence[tuple[object, int]]) -> None:
        self.items = list(items)

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, k: int) -> int:
        dataset, index = self.items[k]
        dataset.fill_cache(index)
        return 0


def _count(items) -> int:
    return len(items)


def fill_cache(plan: Sequence[tuple[str, object, Iterable[int]]], processes: int) -> dict[str, FillReport]:
    """Render into each dataset's cache the indices of ``plan`` that have no entry yet, in ``processes`` worker
    processes (0: in this process), in the order given (an interrupted fill has stored the first ones).

    ``plan``: (name, dataset, indices) triples, e.g. ``("val", val_set, range(64))``; the datasets must
    :func:`support <supports_prefill>` it. Returns a :class:`FillReport` per name. Entries are written atomically by
    the datasets' caches, so runs filling the same cache at once are safe; an entry that exists but turns out
    corrupt when read is re-rendered then, as without a fill.
    """
    processes = non_negative_int("processes", processes)
    start = time.perf_counter()
    items, counts = [], {}
    for name, dataset, indices in plan:
        if not supports_prefill(dataset):
            raise ValueError(f"{name}: {type(dataset).__name__} has no render cache to fill (cache_dir unset, or no "
                             "missing_from_cache / fill_cache methods)")
        indices = list(dict.fromkeys(int(i) for i in indices))
        missing = dataset.missing_from_cache(indices)
        items += [(dataset, i) for i in missing]
        counts[name] = (len(missing), len(indices) - len(missing))
    processes = min(processes, len(items))
    if items:
        log.info("render cache: rendering %s before they are read, with %d process(es)",
                 ", ".join(f"{n} {name} samples ({c} already there)" for name, (n, c) in counts.items() if n),
                 max(processes, 1))
        # Requests of a few items: the workers stay busy, and the order stays close to the one given.
        loader = DataLoader(_Fill(items), batch_size=4 if processes else 1, num_workers=processes,
                            collate_fn=_count)
        for _ in loader:
            pass
    seconds = time.perf_counter() - start
    if items:
        log.info("render cache: %d samples rendered in %.1f s", len(items), seconds)
    return {name: FillReport(n, c, max(processes, 1) if items else 0, seconds) for name, (n, c) in counts.items()}


def upcoming_indices(loader: DataLoader, num_batches: int) -> list[int] | None:
    """The dataset indices that ``loader`` hands out in its next ``num_batches`` batches of the epoch it is in (fewer
    batches if the epoch ends first), in order.

    Works on a copy of the loader's sampler, so the loader, its sampler's epoch and its resume position are left as
    they are. Exact for samplers whose order is a function of their state: sequential, ``DistributedSampler`` and
    its subclasses (``ResumableSampler``: from its resume position on), and ``RandomSampler`` with its own generator
    (a copy of the generator draws the same permutation). None for anything else (a custom batch sampler, a
    RandomSampler on torch's global generator): the caller decides what to fill instead.

    One epoch is enough to fill a cache: once a run has read every sample of it (under DDP, every rank its shard),
    every sample of the dataset is stored, and later epochs read them back.
    """
    num_batches = non_negative_int("num_batches", num_batches)
    if loader.batch_size is None or loader.batch_sampler is None:
        return None
    sampler = loader.sampler
    if isinstance(sampler, RandomSampler):
        if sampler.generator is None:
            return None
        sampler = copy.copy(sampler)
        generator = torch.Generator()
        generator.set_state(loader.sampler.generator.get_state())
        if loader.generator is loader.sampler.generator:
            # A new iterator of the loader draws its workers' base seed from this generator before the sampler's
            # permutation (torch's _BaseDataLoaderIter), with or without workers: draw it too.
            torch.empty((), dtype=torch.int64).random_(generator=generator)
        sampler.generator = generator
    elif isinstance(sampler, DistributedSampler):
        sampler = copy.copy(sampler)  # ResumableSampler resets its resume position when iterated
    elif not isinstance(sampler, SequentialSampler):
        return None
    order, batch_size = list(iter(sampler)), int(loader.batch_size)
    batches = len(order) // batch_size if loader.drop_last else -(-len(order) // batch_size)
    return order[: min(num_batches, batches) * batch_size]
