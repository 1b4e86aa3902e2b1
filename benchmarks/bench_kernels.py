"""The loss's building blocks against their plain versions, and the whole loss with and without shared geometry.

    python benchmarks/bench_kernels.py [--size 128x416] [--batch 4] [--repeats 15]

Each line times one speed-up against what it replaced, interleaved in the same process (medians), after
checking that both give the same values:

- mean-cross-product normals, forward + backward: component maps (``normals_from_depth``) vs ``torch.linalg.cross``
  and ``F.normalize`` over the channel dimension, and its written-out gradient vs autograd through the same
  component maps;
- edge-weight gradients: kornia's Sobel kernel as one depthwise convolution (``image_gradients``) vs
  ``kornia.filters.spatial_gradient``, which convolves every channel as a one-channel image;
- the batch pyramid of the loss (3 coarser levels of the 3 images): pooling each level from the one before vs
  area interpolation of the full-size images;
- the module's 4-level loss, forward + backward on detached predictions: terms sharing their geometry in one
  ``shared_geometry`` scope vs each term computing its own;
- the numba kernels (``selfsup_geo.kernels``) against the torch formulation: the normals from depth, forward +
  backward, and the same 4-level loss with ``kernels`` numba vs torch.

The torch-only comparisons run with the torch backend (what they measured before the numba kernels).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F
from hydra.utils import instantiate
from kornia.filters import spatial_gradient

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_loss import make_inputs
from bench_step import detached
from reference_loss import _mean_cross_product_normals

from selfsup_geo import kernels
from selfsup_geo.config import compose
from selfsup_geo.data import finish_images
from selfsup_geo.geometry import backproject, normals_from_depth
from selfsup_geo.geometry.memo import shared_geometry
from selfsup_geo.geometry.normals import neighbour_differences
from selfsup_geo.lightning.module import _batch_at, _level_size
from selfsup_geo.losses.base import image_gradients


def _component_normals_autograd(depth: torch.Tensor, K: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """``normals_from_depth`` as it was before its gradient was written out: the same component maps, recorded
    op by op by autograd."""
    points = backproject(depth, K)
    right, down, left, up = (d.unbind(1) for d in neighbour_differences(points))
    s = [0.0, 0.0, 0.0]
    for (ax, ay, az), (bx, by, bz) in ((right, down), (down, left), (left, up), (up, right)):
        n = (ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx)
        inv = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).clamp_min(eps * eps).rsqrt()
        s = [acc + c * inv for acc, c in zip(s, n)]
    X, Y, Z = points.unbind(1)
    scale = (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).clamp_min(eps * eps).rsqrt()
    scale = torch.where(s[0] * X + s[1] * Y + s[2] * Z > 0, -scale, scale)
    return torch.stack([c * scale for c in s], 1)


def interleaved(fns: dict, repeats: int) -> dict[str, float]:
    times = {k: [] for k in fns}
    for _ in range(2):
        for fn in fns.values():
            fn()
    for _ in range(repeats):
        for name, fn in fns.items():
            t = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t)
    return {k: statistics.median(v) for k, v in times.items()}


def report(title: str, times: dict[str, float], agreement: str) -> None:
    (new_name, new), (old_name, old) = times.items()
    print(f"{title}: {new_name} {new * 1e3:.1f} ms, {old_name} {old * 1e3:.1f} ms, ratio {new / old:.2f} ({agreement})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", default="128x416")
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    H, W = (int(x) for x in args.size.split("x"))
    inputs = make_inputs(H, W, args.batch)
    print(f"{H}x{W}, batch {args.batch}, torch threads {torch.get_num_threads()}, medians of {args.repeats}")

    depth = (1.0 / (inputs["inv_depth"].detach() + 1e-4)).requires_grad_()
    K = inputs["K"]
    kernels.set_backend("torch")
    diff = (normals_from_depth(depth, K) - _mean_cross_product_normals(depth, K)).abs().max().item()
    report("normals from depth, fwd+bwd", interleaved({
        "components": lambda: normals_from_depth(depth, K).sum().backward(),
        "linalg.cross + F.normalize": lambda: _mean_cross_product_normals(depth, K).sum().backward(),
    }, args.repeats), f"max difference {diff:.1e}")
    diff = (normals_from_depth(depth, K) - _component_normals_autograd(depth, K)).abs().max().item()
    report("normals from depth, fwd+bwd", interleaved({
        "written-out gradient": lambda: normals_from_depth(depth, K).sum().backward(),
        "autograd, component maps": lambda: _component_normals_autograd(depth, K).sum().backward(),
    }, args.repeats), f"max difference {diff:.1e}")

    image = inputs["image"]
    diff = (image_gradients(image) - spatial_gradient(image, mode="sobel", order=1, normalized=True)).abs().max()
    report("Sobel gradients of the image", interleaved({
        "depthwise conv": lambda: image_gradients(image),
        "kornia spatial_gradient": lambda: spatial_gradient(image, mode="sobel", order=1, normalized=True),
    }, args.repeats), f"max difference {diff.item():.1e}")

    batch = {k: inputs[k] for k in ("image", "image_stereo", "image_prev", "K")}
    sizes = [_level_size((H, W), s) for s in range(1, 4)]

    def chained():
        level = batch
        for size in sizes:
            level = _batch_at(level, size, full=batch)

    def direct():
        for size in sizes:
            for key in ("image", "image_stereo", "image_prev"):
                F.interpolate(batch[key], size=size, mode="area")

    level = batch
    for size in sizes:
        level = _batch_at(level, size, full=batch)
    diff = (level["image"] - F.interpolate(batch["image"], size=sizes[-1], mode="area")).abs().max().item()
    report("loss pyramid of the batch", interleaved({"pooled level by level": chained, "area from full size": direct},
                                                   args.repeats), f"coarsest level max difference {diff:.1e}")

    cfg = compose(["paths.output_dir=/tmp/bench_kernels", "loss=full", f"data.height={H}", f"data.width={W}", "data.num_workers=0",
                   f"data.batch_size={args.batch}"])
    datamodule = instantiate(cfg.data)
    datamodule.setup("fit")
    model = instantiate(cfg.model, loss=instantiate(cfg.loss))
    real_batch = finish_images(next(iter(datamodule.train_dataloader())))
    with torch.no_grad():
        predictions = model.predict_geometry(real_batch)

    def loss(enabled):
        with shared_geometry(enabled=enabled):
            out = model.compute_loss(real_batch, detached(predictions))
        out.total.backward()
        return out.total.item()

    diff = abs(loss(True) - loss(False))
    report("4-level loss (conf/loss/full.yaml), fwd+bwd", interleaved({
        "shared geometry": lambda: loss(True), "each term its own": lambda: loss(False),
    }, args.repeats), f"total differs by {diff:.1e}")
    if not kernels.numba_available():
        print("numba is not installed: no kernel comparison")
        return

    def on(backend, fn):
        def run():
            with kernels.use_backend(backend):
                return fn()
        return run

    def normals_step():
        normals_from_depth(depth, K).sum().backward()

    with kernels.use_backend("numba"):
        numba_normals = normals_from_depth(depth, K)
    diff = (numba_normals - normals_from_depth(depth, K)).abs().max().item()
    report("normals from depth, fwd+bwd", interleaved({
        "numba kernels": on("numba", normals_step), "torch (written-out gradient)": on("torch", normals_step),
    }, args.repeats), f"max difference {diff:.1e}")
    diff = abs(on("numba", lambda: loss(True))() - loss(True))
    report("4-level loss (conf/loss/full.yaml), fwd+bwd", interleaved({
        "kernels=numba": on("numba", lambda: loss(True)), "kernels=torch": on("torch", lambda: loss(True)),
    }, args.repeats), f"total differs by {diff:.1e}")


if __name__ == "__main__":
    main()
