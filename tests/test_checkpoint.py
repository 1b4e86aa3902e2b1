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


def test_a_renamed_loss_option_loads_as_its_new_spelling(trained_checkpoint, tmp_path):
    """A checkpoint whose stored loss spells an option the old way (``fronto_parallel_alternative``, now
    ``plane_alternatives``) loads, with a warning that names it, into the loss of the new spelling; predict, export
    and evaluate, which load through ``load_module``, take it too."""
    checkpoint = torch.load(trained_checkpoint, map_location="cpu", weights_only=False)
    checkpoint["selfsup_geo_config"]["loss"]["terms"]["depth_normal"]["fronto_parallel_alternative"] = True
    old = tmp_path / "old.ckpt"
    torch.save(checkpoint, old)
    with pytest.warns(UserWarning, match=r"old\.ckpt.*fronto_parallel_alternative=True read as "
                                         r"\{'plane_alternatives': \['fronto_parallel'\]\}"):
        module, cfg = load_module(old)
    assert list(cfg.loss.terms.depth_normal.plane_alternatives) == ["fronto_parallel"]
    assert "fronto_parallel_alternative" not in cfg.loss.terms.depth_normal
    assert module.run_config["loss"]["terms"]["depth_normal"]["plane_alternatives"] == ["fronto_parallel"]
    reference, _ = load_module(trained_checkpoint)
    for a, b in zip(module.state_dict().values(), reference.state_dict().values()):
        assert torch.equal(a, b)

    both = tmp_path / "both.ckpt"
    checkpoint["selfsup_geo_config"]["loss"]["terms"]["depth_normal"]["plane_alternatives"] = ["ground"]
    torch.save(checkpoint, both)
    with pytest.raises(CheckpointError, match=r"both\.ckpt.*both the old option 'fronto_parallel_alternative' and its new form"):
        load_module(both)


def test_migration_leaves_a_current_loss_alone():
    from selfsup_geo.checkpoint import migrate_loss_config

    loss = compose(["loss=full"]).loss
    migrated, changed = migrate_loss_config(loss)
    assert changed == [] and migrated == loss
