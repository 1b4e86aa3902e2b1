"""DDP check of ``gpu_bench.py``: the training step wrapped in DistributedDataParallel on one node.

``ddp_check`` runs a 1-process group in the calling process (the same rank function, world size 1: the baseline
of the scaling, without a second start-up of torch) and then spawns (``torch.multiprocessing``, start method
spawn) an N-process group, nccl on CUDA (one GPU per rank; gloo, a wiring check
only, if ranks must share a GPU), gloo on the CPU. Each rank builds the same model, wraps the same step as ``gpu_bench``'s (nets, pyramid
loss, backward, Adam) in DDP like Lightning's ``strategy=ddp`` (SyncBatchNorm on CUDA as ``conf/trainer/ddp.yaml``,
``find_unused_parameters=False``), runs warm-up steps and then timed steps on the batches the parent rendered,
each rank its own batch of B samples. Total samples/s = world * steps * B / wall time of the timed steps
(between two all-reduces); scaling = that over the 1-process figure, ideal = world.

The ranks meet through a file in a fresh temporary directory (``init_method=file://``), not a TCP port: a port
that was free when the parent chose it can be taken before rank 0 binds it (a rank's own retrying connect can
land on it), and the ranks then wait on each other forever. Each rank records the phase it has reached
(``phase_<rank>``: init, model, warmup, timed, done), so a group that runs out of time says where each rank stood.

Nothing can hang it: the process group has a timeout, the parent waits for each group until a deadline and then
terminates (SIGTERM, then SIGKILL) every rank still alive, and a failed rank makes spawn end the others; each
rank destroys its process group on the way out. A failure is reported in the result (``error``), not raised;
a group whose rank 0 wrote its figures but whose ranks did not exit keeps the figures, with a ``warning``.
"""

from __future__ import annotations

import json
import os
import re
import tempfile
import time
import traceback
import uuid
from datetime import timedelta
from pathlib import Path

import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from _gpu_parts import autocast_for, build_model, format_batch, memory_format, sync
from torch.nn.parallel import DistributedDataParallel


class _StepModule(torch.nn.Module):
    """DDP hooks into ``forward``: the model's training loss as a forward (as Lightning's wrapper does)."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, batch):
        return self.model.compute_loss(batch, self.model.predict_geometry(batch)).total


def _phase_path(spec: dict, rank: int) -> Path:
    return Path(spec["result"]).with_name(f"phase_{rank}")


def _worker(rank: int, world: int, rendezvous: str, backend: str, spec: dict) -> None:
    """One rank: init the group, time ``spec['steps']`` DDP steps, rank 0 writes ``spec['result']`` (JSON).

    ``rendezvous``: a path that does not exist yet, the same for every rank of the group (a FileStore).
    """

    def reached(phase: str) -> None:
        _phase_path(spec, rank).write_text(phase)

    reached("init")
    cuda = spec["device"] == "cuda"
    device = torch.device("cuda", rank % torch.cuda.device_count()) if cuda else torch.device("cpu")
    if cuda:
        torch.cuda.set_device(device)
        torch.backends.cudnn.benchmark = True
        torch.backends.cuda.matmul.allow_tf32 = torch.backends.cudnn.allow_tf32 = True
    dist.init_process_group(backend, init_method=f"file://{rendezvous}", rank=rank, world_size=world,
                            timeout=timedelta(seconds=spec["pg_timeout_s"]))  # fmt: skip
    try:
        reached("model")
        model = build_model(spec["model"], device)
        if cuda and world > 1:
            model = torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
        model.to(memory_format=memory_format(spec["channels_last"]))
        ddp = DistributedDataParallel(_StepModule(model), device_ids=[device.index] if cuda else None)
        optimizer = torch.optim.Adam(ddp.parameters(), lr=1e-4)
        batches = [format_batch({k: v.to(device) for k, v in b.items()}, spec["channels_last"])
                   for b in torch.load(spec["batches"], weights_only=True)]  # fmt: skip
        autocast = autocast_for(device, spec["precision"])
        flag = torch.zeros(1, device=device)

        def step(batch):
            optimizer.zero_grad(set_to_none=True)
            with autocast():
                loss = ddp(batch)
            loss.backward()
            optimizer.step()

        reached("warmup")
        for i in range(spec["warmup"]):
            step(batches[(i + rank) % len(batches)])
        dist.all_reduce(flag)
        sync(device)
        reached("timed")
        start = time.perf_counter()
        for i in range(spec["steps"]):
            step(batches[(i + rank) % len(batches)])
        dist.all_reduce(flag)  # waits for every rank's last step
        sync(device)
        seconds = time.perf_counter() - start
        if rank == 0:
            B = batches[0]["image"].shape[0]
            Path(spec["result"]).write_text(json.dumps({"seconds": seconds, "steps": spec["steps"],
                                                        "samples_per_s": world * spec["steps"] * B / seconds}))
        reached("done")
    except BaseException:
        traceback.print_exc()
        raise
    finally:
        dist.destroy_process_group()


def _cause(text: str) -> str:
    """The line of an error message (or of a rank's traceback) that names the exception, at most 300 characters."""
    lines = [line for line in text.strip().splitlines() if line.strip()]
    named = [line for line in lines if re.match(r"[\w.]+(Error|Exception|Interrupt)\b", line)]
    return (named[-1] if named else lines[0] if lines else "")[:300]


def _rendezvous(spec: dict, world: int) -> str:
    """A fresh FileStore path for one group (a store file left by an earlier group must not be reused)."""
    return str(Path(spec["result"]).with_name(f"rendezvous_{world}_{uuid.uuid4().hex}"))


def _where(spec: dict, world: int) -> str:
    """Each rank's last phase, e.g. ``rank 0: timed, rank 1: init`` (``not started``: it never reached init)."""
    phases = []
    for rank in range(world):
        path = _phase_path(spec, rank)
        phases.append(f"rank {rank}: {path.read_text() if path.exists() else 'not started'}")
    return ", ".join(phases)


def _clear(spec: dict, world: int) -> None:
    Path(spec["result"]).unlink(missing_ok=True)
    for rank in range(world):
        _phase_path(spec, rank).unlink(missing_ok=True)


def _run_here(backend: str, spec: dict) -> dict:
    """The 1-process group, in this process (a single rank cannot wait on another)."""
    _clear(spec, 1)
    start = time.monotonic()
    row = {"procs": 1, "backend": backend, "where": "this process"}
    try:
        _worker(0, 1, _rendezvous(spec, 1), backend, spec)
    except Exception as err:  # noqa: BLE001 - whatever failed, the report says so and the run goes on
        row["error"] = f"{type(err).__name__}: {_cause(str(err))}"
    row["wall_s"] = time.monotonic() - start
    if "error" not in row:
        row.update(json.loads(Path(spec["result"]).read_text()))
    return row


def _run_group(world: int, backend: str, spec: dict, deadline: float) -> dict:
    """Spawn ``world`` ranks and wait for them until ``deadline`` (time.monotonic()); the rank-0 result or error."""
    _clear(spec, world)
    start = time.monotonic()
    context = mp.start_processes(_worker, args=(world, _rendezvous(spec, world), backend, spec), nprocs=world,
                                 join=False, start_method="spawn")  # fmt: skip
    row = {"procs": world, "backend": backend, "where": "spawned"}
    try:
        while not context.join(timeout=1.0, grace_period=5.0):
            if time.monotonic() > deadline:
                stood = _where(spec, world)
                if Path(spec["result"]).exists():  # measured; only the exit hung
                    row["warning"] = f"ranks still alive {time.monotonic() - start:.0f} s after spawn ({stood})"
                else:
                    row["error"] = f"timed out after {time.monotonic() - start:.0f} s ({stood})"
                break
    except Exception as err:  # noqa: BLE001 - a rank failed (spawn has ended the others): reported, not raised
        row["error"] = f"{type(err).__name__}: {_cause(str(err))}"
    finally:
        for p in context.processes:
            if p.is_alive():
                p.terminate()
        for p in context.processes:
            p.join(5.0)
            if p.is_alive():
                p.kill()
                p.join(5.0)
    row["wall_s"] = time.monotonic() - start
    if "error" not in row:
        row.update(json.loads(Path(spec["result"]).read_text()))
    return row


def ddp_check(procs: int, model: str, batches: list, device: torch.device, precision: str, channels_last: bool,
              steps: int, warmup: int, seconds: float) -> dict:
    """The 1-process and ``procs``-process DDP groups (module docstring), all within ``seconds`` of wall time.

    Args:
        batches: CPU batches (dicts of (B,...) tensors), handed to every rank through a temporary file.

    Returns ``{"groups": [row of 1 process, row of procs processes], "scaling", "ideal", "note"}``; a row holds
    procs, backend, seconds, steps, samples_per_s, wall_s (spawn to exit), or ``error``.
    """
    cuda = device.type == "cuda"
    gpus = torch.cuda.device_count() if cuda else 0
    note = ""
    if cuda and procs > gpus:
        note = f"{procs} ranks share {gpus} GPU(s) over gloo: a wiring check, not a scaling measurement"
    deadline = time.monotonic() + seconds
    with tempfile.TemporaryDirectory(prefix="gpu_bench_ddp_") as tmp:
        path = os.path.join(tmp, "batches.pt")
        torch.save([{k: v.cpu() for k, v in b.items()} for b in batches], path)
        spec = {"device": device.type, "model": model, "precision": precision, "channels_last": channels_last,
                "steps": steps, "warmup": warmup, "batches": path, "result": os.path.join(tmp, "result.json"),
                "pg_timeout_s": max(30.0, seconds / 2)}  # fmt: skip
        groups = [_run_here("nccl" if cuda else "gloo", spec)]
        if procs > 1 and "error" not in groups[0]:
            groups.append(_run_group(procs, "nccl" if cuda and procs <= gpus else "gloo", spec, deadline))
    out = {"groups": groups, "ideal": procs, "note": note, "precision": precision,
           "memory_format": "channels_last" if channels_last else "contiguous"}  # fmt: skip
    ok = [g for g in groups if "error" not in g]
    if procs > 1 and len(ok) == 2:
        out["scaling"] = ok[1]["samples_per_s"] / ok[0]["samples_per_s"]
    return out
