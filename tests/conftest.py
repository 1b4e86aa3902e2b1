import os

import pytest
import torch

# Keep BLAS/OpenMP to the two cores of the CI machine and out of the way of DataLoader workers.
os.environ.setdefault("OMP_NUM_THREADS", "2")
# The synthetic world's render cache (conf/data/synthetic.yaml) goes to a folder of this test session, not to the
# user's ~/.cache; subprocesses inherit it.
if "SELFSUP_GEO_CACHE" not in os.environ:
    import atexit
    import shutil
    import tempfile

    os.environ["SELFSUP_GEO_CACHE"] = tempfile.mkdtemp(prefix="selfsup_geo_test_cache_")
    atexit.register(shutil.rmtree, os.environ["SELFSUP_GEO_CACHE"], ignore_errors=True)  # made here, gone at exit


@pytest.fixture
def tiny_overrides(tmp_path):
    """Config overrides for a training run of a few seconds on the synthetic world."""
    return [
        f"paths.output_dir={tmp_path}",
        "data.height=64",
        "data.width=192",
        "data.batch_size=2",
        "data.num_train=8",
        "data.num_val=2",
        "data.num_test=2",
        "data.num_workers=0",
        "callbacks.progress_bar=null",
        "callbacks.model_summary=null",
    ]


@pytest.fixture
def one_thread():
    """One intra-op thread: on a shared 2-core machine a second OpenMP thread that waits for a busy core makes
    convolutions many times slower. Use with ``pytestmark = pytest.mark.usefixtures("one_thread")``."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory):
    """``last.ckpt`` of a 2-step training at 64x192 (small nets, loss=full), shared by the tests that load one."""
    from selfsup_geo.config import compose
    from selfsup_geo.train import train

    out = tmp_path_factory.mktemp("tiny_run")
    train(compose([
        f"paths.output_dir={out}", "data.height=64", "data.width=192", "data.batch_size=2", "data.num_train=4",
        "data.num_val=2", "data.num_test=2", "data.num_workers=0", "callbacks.progress_bar=null",
        "callbacks.model_summary=null", "callbacks.visualization=null", "logger=none", "trainer.max_steps=2",
        "trainer.val_check_interval=2", "test=false", "validate_untrained=false",
    ]))
    return out / "checkpoints" / "last.ckpt"
