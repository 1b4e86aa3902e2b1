"""python -m selfsup_geo.export: ONNX (onnxruntime) and TorchScript files reproduce the PyTorch nets within
1e-4 at two resolutions and batch sizes, and a file that does not reproduce them fails the export."""

import json

import numpy as np
import pytest
import torch
from torch import nn

from selfsup_geo.checkpoint import load_module
from selfsup_geo.config import compose
from selfsup_geo.export import ExportError, FinestScale, NetSpec, export, export_net
from selfsup_geo.models import DepthNet

TOLERANCE = 1e-4
SIZES = [(1, 64, 192), (2, 83, 250)]  # the training size, and another one with odd sides


@pytest.fixture(scope="module")
def checkpoint(tiny_checkpoint):
    return tiny_checkpoint


def reference(module, net, inputs):
    """The PyTorch nets' outputs, called directly (not through the export wrappers)."""
    with torch.no_grad():
        if net == "depth_net":
            return [module.depth_net(*inputs)]
        if net == "normal_net":
            return [module.normal_net(*inputs)]
        return list(module.pose_net(*inputs))


def inputs_for(net, b, h, w, seed):
    g = torch.Generator().manual_seed(seed)
    return tuple(torch.rand(b, 3, h, w, generator=g) for _ in range(2 if net == "pose_net" else 1))


def check_files(module, manifest, out_dir, run_file, nets=("depth_net", "normal_net", "pose_net")):
    assert set(manifest["nets"]) == set(nets)
    for net, entry in manifest["nets"].items():
        assert entry["max_abs_diff"] <= TOLERANCE
        assert [c["input"][2:] for c in entry["parity"]] == [[h, w] for _, h, w in SIZES]
        for i, (b, h, w) in enumerate(SIZES):
            inputs = inputs_for(net, b, h, w, seed=100 + i)
            got = run_file(out_dir / entry["file"], entry, inputs)
            expected = reference(module, net, inputs)
            assert len(got) == len(expected) == len(entry["outputs"])
            for g, e in zip(got, expected):
                assert g.shape == tuple(e.shape)
                assert np.abs(g - e.numpy()).max() <= TOLERANCE, (net, b, h, w)


def test_onnx_export_matches_pytorch_in_onnxruntime_at_two_resolutions(checkpoint, tmp_path):
    # NormalNet and PoseNet: DepthNet is NormalNet's encoder-decoder with another head (and the same wrapper), and
    # torch.export takes some 25 s a net here; the TorchScript test below exports all three.
    ort = pytest.importorskip("onnxruntime")
    cfg = compose(
        [
            f"ckpt_path={checkpoint}",
            "format=onnx",
            "nets=[normal,pose]",
            f"output={tmp_path}",
            f"parity.sizes={[list(s) for s in SIZES]}",
        ],
        config_name="export",
    )
    manifest = export(cfg)
    assert json.loads((tmp_path / "manifest_onnx.json").read_text()) == manifest
    module, _ = load_module(checkpoint)

    def run_onnx(path, entry, inputs):
        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        assert [i.name for i in session.get_inputs()] == entry["inputs"]
        return session.run(None, {n: x.numpy() for n, x in zip(entry["inputs"], inputs)})

    check_files(module, manifest, tmp_path, run_onnx, nets=("normal_net", "pose_net"))


def test_torchscript_export_matches_pytorch_at_two_resolutions(checkpoint, tmp_path):
    cfg = compose(
        [
            f"ckpt_path={checkpoint}",
            "format=torchscript",
            f"output={tmp_path}",
            f"parity.sizes={[list(s) for s in SIZES]}",
        ],
        config_name="export",
    )
    manifest = export(cfg)
    module, _ = load_module(checkpoint)

    def run_torchscript(path, entry, inputs):
        loaded = torch.jit.load(str(path))
        with torch.no_grad():
            out = loaded(*inputs)
        return [t.numpy() for t in (out if isinstance(out, tuple) else (out,))]

    check_files(module, manifest, tmp_path, run_torchscript)


class ValueDependentNet(nn.Module):
    """Python control flow on tensor values: a trace freezes the branch of its example input."""

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return image[:, :1] * 2.0 if image.mean() > 0.25 else image[:, :1]


def test_an_export_that_does_not_reproduce_pytorch_fails(tmp_path):
    spec = NetSpec("value_dependent_net", ValueDependentNet(), ("image",), ("inv_depth",))
    example = (torch.zeros(2, 3, 32, 48),)  # traced on the identity branch; random inputs take the other one
    with pytest.raises(
        ExportError,
        match=r"value_dependent_net: the torchscript export differs from PyTorch by "
        r"\d[0-9.]* > tolerance 0\.0001",
    ):
        export_net(spec, "torchscript", tmp_path / "v.pt", example, [(1, 32, 48), (1, 40, 56)], TOLERANCE)


def test_finest_scale_of_a_multi_scale_net_is_exported():
    net = DepthNet("resnet18_small", scales=(2, 0, 1)).eval()
    x = torch.rand(1, 3, 64, 96)
    with torch.no_grad():
        assert torch.equal(FinestScale(net)(x), net(x)[1])
        assert FinestScale(net)(x).shape == (1, 1, 64, 96)


def test_bad_export_options_are_named(checkpoint, tmp_path):
    with pytest.raises(ExportError, match="mandatory value.* not set: ckpt_path"):
        export(compose(["format=onnx"], config_name="export"))
    with pytest.raises(ExportError, match="format='tflite': choose one of onnx, torchscript"):
        export(
            compose([f"ckpt_path={checkpoint}", "format=tflite", f"output={tmp_path}"], config_name="export")
        )
    with pytest.raises(ExportError, match=r"nets=\['depth', 'flow'\]: unknown \['flow'\]"):
        export(
            compose(
                [f"ckpt_path={checkpoint}", "nets=[depth,flow]", f"output={tmp_path}"], config_name="export"
            )
        )
    with pytest.raises(ExportError, match="at least two different resolutions"):
        export(
            compose(
                [f"ckpt_path={checkpoint}", "parity.sizes=[[1,64,192],[2,64,192]]", f"output={tmp_path}"],
                config_name="export",
            )
        )
