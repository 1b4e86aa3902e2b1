"""Loading a trained module back from its checkpoint, and the errors for checkpoints that do not fit."""

import pytest
import torch

from selfsup_geo.checkpoint import CheckpointError, load_module
from selfsup_geo.config import compose


@pytest.fixture(scope="module")
def trained_checkpoint(tiny_checkpoint):
    return tiny_checkpoint


def test_load_module_rebuilds_the_trained_nets(trained_checkpoint):
    module, cfg = load_module(trained_checkpoint)
    state = torch.load(trained_checkpoint, map_location="cpu", weights_only=False)["state_dict"]
    for key, value in module.state_dict().items():
        assert torch.equal(value, state[key]), key
    assert not module.training
    assert cfg.model.depth_net.encoder == "resnet18_small"
    out = module(torch.rand(1, 3, 64, 192))
    assert out["depth"].shape == (1, 1, 64, 192) and out["normals"].shape == (1, 3, 64, 192)


def test_checkpoint_of_another_architecture_is_refused(trained_checkpoint):
    other = compose(["model=paper"])
    with pytest.raises(CheckpointError, match=r"another architecture.*(missing|unexpected|shape)"):
        load_module(trained_checkpoint, model_config={"model": other.model, "loss": other.loss})


def test_missing_and_corrupt_checkpoints_name_the_file(tmp_path):
    with pytest.raises(CheckpointError, match="no such file"):
        load_module(tmp_path / "nope.ckpt")
    bad = tmp_path / "bad.ckpt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match=r"bad\.ckpt.*cannot be read"):
        load_module(bad)
    foreign = tmp_path / "foreign.ckpt"
    torch.save({"state_dict": {}}, foreign)
    with pytest.raises(CheckpointError, match="carries no 'selfsup_geo_config'"):
        load_module(foreign)
