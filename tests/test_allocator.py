"""keep_freed_memory (selfsup_geo/allocator.py): freed blocks stay with the process and are reused without page
faults; the training entry point sets it unless the config says otherwise. Measured in fresh processes, so that
this test process's allocator is left as it is."""

import subprocess
import sys
import textwrap

import pytest
from omegaconf import OmegaConf

from selfsup_geo import process as process_module
from selfsup_geo import train as train_module
from selfsup_geo.config import compose

# Allocate, touch and free a 64 MiB block ten times; report the resident growth that the last free left behind and
# the minor page faults of the last nine rounds.
PROBE = textwrap.dedent("""
    import resource, sys
    import numpy as np
    from selfsup_geo.allocator import keep_freed_memory
    kept = keep_freed_memory() if sys.argv[1] == "keep" else False

    def rss():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * resource.getpagesize()

    before = rss()
    block = np.ones(64 << 20, np.uint8); del block
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(9):
        block = np.ones(64 << 20, np.uint8); del block
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults
    print(kept, rss() - before, faults)
""")


def probe(mode: str) -> tuple[bool, int, int]:
    out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True).stdout
    kept, retained, faults = out.split()
    return kept == "True", int(retained), int(faults)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_freed_blocks_stay_with_the_process_and_are_reused_without_faults():
    kept, retained, faults = probe("keep")
    if not kept:
        pytest.skip("not glibc: keep_freed_memory leaves the allocator as it is")
    _, retained_default, faults_default = probe("default")
    assert retained_default < 16 << 20  # glibc's default: the 64 MiB block is unmapped when freed
    assert retained >= 60 << 20  # kept: freed, yet still the process's memory, for the next allocation
    # Nine more rounds reuse that memory: (almost) no page faults, against a fresh mapping per round by default.
    assert faults < 200 and faults < faults_default / 10


def test_the_training_entry_point_sets_it_unless_told_not_to(monkeypatch, tiny_overrides):
    assert OmegaConf.load(train_module.CONFIG_DIR / "train.yaml").keep_freed_memory is True
    calls = []
    monkeypatch.setattr(process_module, "keep_freed_memory", lambda: calls.append(1) or True)  # what train calls
    for value, expected in (("true", [1]), ("false", [])):
        calls.clear()
        cfg = compose([f"keep_freed_memory={value}", "debug=fast_dev_run", *tiny_overrides])
        train_module.train(cfg)
        assert calls == expected



@pytest.mark.parametrize("value, expected", [("true", [1]), ("false", [])])
def test_predict_and_evaluate_set_it_before_they_load_anything_unless_told_not_to(monkeypatch, tmp_path, value,
                                                                                    expected):
    from selfsup_geo import evaluate as evaluate_module
    from selfsup_geo.checkpoint import CheckpointError
    from selfsup_geo.predict import cli as predict_module
    from selfsup_geo.predict.errors import PredictError

    missing = tmp_path / "missing.ckpt"
    for name, module, run, error, overrides in (
        ("predict", predict_module, predict_module.predict, PredictError,
         [f"ckpt_path={missing}", f"input={tmp_path / 'no_such_images'}", f"output={tmp_path / 'out'}"]),
        ("evaluate", evaluate_module, evaluate_module.evaluate, CheckpointError,
         [f"ckpt_path={missing}", "task=depth", f"data.root={tmp_path}", f"paths.output_dir={tmp_path}"]),
    ):
        assert OmegaConf.load(train_module.CONFIG_DIR / f"{name}.yaml").keep_freed_memory is True
        calls = []
        monkeypatch.setattr(process_module, "keep_freed_memory", lambda calls=calls: calls.append(1) or True)
        with pytest.raises(error):  # stops at the missing input or checkpoint, after the setting
            run(compose([f"keep_freed_memory={value}", *overrides], config_name=name))
        assert calls == expected, name
