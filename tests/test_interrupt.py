"""A killed run: checkpoint writes are atomic, and a SIGKILLed training restarted with ckpt_path=last resumes from
its last checkpoint and ends exactly where an uninterrupted run ends."""

import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from lightning.pytorch.callbacks import Callback

from selfsup_geo.checkpoint import load_checkpoint
from selfsup_geo.config import compose
from selfsup_geo.lightning import reliability
from selfsup_geo.lightning.reliability import AtomicCheckpointIO
from selfsup_geo.train import train

REPO = Path(__file__).resolve().parents[1]


pytestmark = pytest.mark.usefixtures("one_thread")


def _env():
    env = dict(os.environ, OMP_NUM_THREADS="1", HYDRA_FULL_ERROR="0")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), str(REPO / "tests"), env.get("PYTHONPATH", "")])
    return env


def _checkpoint(step: int) -> dict:
    return {"state_dict": {"w": torch.full((1000,), float(step))}, "global_step": step}


def _half_then(action):
    """A torch.save that writes half of the real bytes to the file, then runs ``action`` (a crash or a kill)."""
    real_save = torch.save

    def save(obj, f, *args, **kwargs):
        import io

        buffer = io.BytesIO()
        real_save(obj, buffer, *args, **kwargs)
        f.write(buffer.getvalue()[: len(buffer.getvalue()) // 2])
        f.flush()
        action()

    return save


def _interrupt():
    raise KeyboardInterrupt  # what a SIGINT raises in the middle of the write


def test_interrupted_write_leaves_the_previous_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / "last.ckpt"
    io = AtomicCheckpointIO()
    io.save_checkpoint(_checkpoint(1), path)
    monkeypatch.setattr(torch, "save", _half_then(_interrupt))
    with pytest.raises(KeyboardInterrupt):
        io.save_checkpoint(_checkpoint(2), path)
    monkeypatch.undo()
    assert torch.load(path, weights_only=True)["global_step"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["last.ckpt"]  # the partial temp file is gone

    # The control: the same fault in a plain write corrupts the file, so the fault is a real one.
    monkeypatch.setattr(torch, "save", _half_then(_interrupt))
    with pytest.raises(KeyboardInterrupt), open(path, "wb") as f:
        torch.save(_checkpoint(2), f)
    monkeypatch.undo()
    with pytest.raises((RuntimeError, EOFError, pickle.UnpicklingError)):
        torch.load(path, weights_only=True)


def test_sigkill_in_the_middle_of_a_write_leaves_the_previous_checkpoint(tmp_path):
    path = tmp_path / "last.ckpt"
    AtomicCheckpointIO().save_checkpoint(_checkpoint(1), path)
    script = (
        "import os, signal, sys, torch\n"
        "sys.path.insert(0, sys.argv[2])\n"
        "from test_interrupt import _checkpoint, _half_then\n"
        "from selfsup_geo.lightning.reliability import AtomicCheckpointIO\n"
        "torch.save = _half_then(lambda: os.kill(os.getpid(), signal.SIGKILL))\n"
        "AtomicCheckpointIO().save_checkpoint(_checkpoint(2), sys.argv[1])\n"
    )
    out = subprocess.run([sys.executable, "-c", script, str(path), str(REPO / "tests")], env=_env(),
                         capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == -signal.SIGKILL, out.stderr[-2000:]
    assert torch.load(path, weights_only=True)["global_step"] == 1
    stale = [p for p in tmp_path.iterdir() if p.name.startswith(".last.ckpt.tmp-")]
    assert len(stale) == 1 and 0 < stale[0].stat().st_size  # the killed writer's half-written temp file
    AtomicCheckpointIO().save_checkpoint(_checkpoint(3), path)
    assert [p.name for p in tmp_path.iterdir()] == ["last.ckpt"]  # the next write clears it up
    assert torch.load(path, weights_only=True)["global_step"] == 3


def test_atomic_save_writes_no_temp_in_the_system_temp_folder(tmp_path, monkeypatch):
    """The temp file is in the checkpoint's own folder (a rename across filesystems would be a copy)."""
    seen = []
    real_open = open

    def recording_open(file, *args, **kwargs):
        seen.append(Path(file))
        return real_open(file, *args, **kwargs)

    monkeypatch.setattr("builtins.open", recording_open)
    reliability.atomic_torch_save(_checkpoint(1), tmp_path / "x.ckpt")
    monkeypatch.undo()
    assert [p.parent for p in seen] == [tmp_path] and seen[0].name.startswith(".x.ckpt.tmp-")


# ---- a real training process, killed with SIGKILL -----------------------------------------------------------

EVERY, MAX_STEPS = 2, 14
TINY = ["data.height=32", "data.width=96", "data.batch_size=1", "data.num_train=3", "data.num_val=1",
        "data.num_workers=0", "model.loss_scales=1", "callbacks.progress_bar=null", "callbacks.model_summary=null",
        "callbacks.model_checkpoint=null", "logger=none", "test=false", "validate_untrained=false",
        "trainer.val_check_interval=1000", "trainer.num_sanity_val_steps=0", "+trainer.enable_progress_bar=false",
        "trainer.deterministic=true", "seed=3", f"checkpoint_every_n_steps={EVERY}", f"trainer.max_steps={MAX_STEPS}"]


class RecordStart(Callback):
    def on_train_start(self, trainer, pl_module):
        self.start_step = trainer.global_step


def _wait_for_checkpoint(path: Path, proc: subprocess.Popen, min_step: int, timeout: float = 300) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, "training ended before it could be killed:\n" + proc.stderr.read()[-3000:]
        if path.is_file() and torch.load(path, weights_only=False)["global_step"] >= min_step:
            return  # (reading while it may be rewritten is safe: the file is only ever replaced whole)
        time.sleep(0.05)
    raise AssertionError(f"no checkpoint at step >= {min_step} within {timeout} s")


def test_sigkilled_training_resumes_from_its_last_checkpoint_and_ends_as_an_uninterrupted_one(tmp_path):
    run_dir = tmp_path / "killed"
    last = run_dir / "checkpoints" / "last.ckpt"
    proc = subprocess.Popen([sys.executable, "-m", "selfsup_geo.train", f"hydra.run.dir={run_dir}", *TINY],
                            cwd=tmp_path, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        _wait_for_checkpoint(last, proc, min_step=2 * EVERY)  # step 4: in the middle of epoch 1 (3 batches each)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    saved = load_checkpoint(last)  # loadable, whenever the kill came
    killed_at = saved["global_step"]
    assert killed_at % EVERY == 0 and 2 * EVERY <= killed_at < MAX_STEPS

    recorder = RecordStart()
    train(compose([f"paths.output_dir={run_dir}", "ckpt_path=last", *TINY]), extra_callbacks=[recorder])
    assert recorder.start_step == killed_at  # lost: only the steps after the last checkpoint
    resumed = torch.load(last, weights_only=False)
    assert resumed["global_step"] == MAX_STEPS

    train(compose([f"paths.output_dir={tmp_path / 'whole'}", *TINY]))
    whole = torch.load(tmp_path / "whole" / "checkpoints" / "last.ckpt", weights_only=False)
    for key, value in whole["state_dict"].items():
        assert torch.equal(value, resumed["state_dict"][key]), key
