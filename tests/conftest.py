import os

import pytest

# Keep BLAS/OpenMP to the two cores of the CI machine and out of the way of DataLoader workers.
os.environ.setdefault("OMP_NUM_THREADS", "2")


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
