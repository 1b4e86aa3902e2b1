"""The loss toolkit against a direct, unfused reference implementation of the same six terms.

    python benchmarks/bench_loss.py [--size 128x416] [--batch 4] [--repeats 10]

Inputs are a synthetic-world batch with predictions made from its ground truth plus noise (so every term is
non-trivial), all requiring gradients. Both implementations run forward + backward of the paper's weighted
loss (conf/loss/full.yaml) on one scale; the script first checks that they agree term by term, then prints
the median time of each and the ratio, measured in the same process, interleaved, so the ratio holds on a
busy machine.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch
from hydra.utils import instantiate

sys.path.insert(0, str(Path(__file__).resolve().parent))
import reference_loss

from selfsup_geo.config import compose
from selfsup_geo.data import SyntheticStreetDataset
from selfsup_geo.geometry import pose_vec_to_mat


def make_inputs(height: int, width: int, batch: int, seed: int = 0) -> dict[str, torch.Tensor]:
    """A synthetic batch and noisy predictions (inverse depth, normals at t and t-1, pose) with gradients."""
    data = SyntheticStreetDataset("val", batch, height, width, seed=seed)
    samples = [data[i] for i in range(batch)]
    b = {k: torch.stack([s[k] for s in samples]) for k in samples[0]}
    g = torch.Generator().manual_seed(seed)

    def noisy_inv(depth):
        inv = torch.where(depth > 0, 1.0 / depth.clamp_min(1e-3), torch.full_like(depth, 0.01))
        return (inv * (1 + 0.1 * torch.randn(inv.shape, generator=g))).clamp(0, 1)

    def noisy_normals(n):
        n = torch.where(n.abs().sum(1, keepdim=True) > 0, n, torch.tensor([0.0, 0.0, -1.0]).view(1, 3, 1, 1))
        return torch.nn.functional.normalize(n + 0.1 * torch.randn(n.shape, generator=g), dim=1)

    noise = pose_vec_to_mat(0.01 * torch.randn(batch, 6, generator=g))
    inputs = {
        "image": b["image"], "image_stereo": b["image_stereo"], "image_prev": b["image_prev"], "K": b["K"],
        "T_stereo": b["T_stereo"], "inv_depth": noisy_inv(b["depth_gt"]), "inv_depth_prev": noisy_inv(b["depth_gt_prev"]),
        "normals": noisy_normals(b["normals_gt"]), "normals_prev": noisy_normals(b["normals_gt_prev"]),
        "T_t_to_prev": noise @ b["pose_gt"],
    }
    for k in ("inv_depth", "inv_depth_prev", "normals", "normals_prev", "T_t_to_prev"):
        inputs[k] = inputs[k].clone().requires_grad_(True)
    return inputs


def timed(fn, inputs) -> float:
    for v in inputs.values():
        v.grad = None
    start = time.perf_counter()
    fn(inputs).backward()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", default="128x416")
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    height, width = (int(x) for x in args.size.split("x"))
    inputs = make_inputs(height, width, args.batch)
    toolkit = instantiate(compose(["paths.output_dir=/tmp/bench_loss", "loss=full"]).loss)

    out = toolkit(inputs)
    total_ref, raw_ref = reference_loss.full_loss(inputs)
    print(f"{height}x{width}, batch {args.batch}, torch threads {torch.get_num_threads()}")
    print("term              toolkit       reference     rel. diff")
    for name, value in out.raw.items():
        ref = raw_ref[name]
        print(f"  {name:16s} {value.item():12.6g}  {ref.item():12.6g}  {abs(value - ref).item() / max(abs(ref.item()), 1e-12):9.1e}")
    agree = torch.allclose(out.total, total_ref, rtol=1e-4)
    print(f"  total            {out.total.item():12.6g}  {total_ref.item():12.6g}  {'agree' if agree else 'DIFFER'}")
    if not agree:
        raise SystemExit("the toolkit and the reference disagree; timing them would be meaningless")

    times = {"toolkit": [], "reference": []}
    fns = {"toolkit": lambda x: toolkit(x).total, "reference": lambda x: reference_loss.full_loss(x)[0]}
    for name, fn in fns.items():  # warm-up
        timed(fn, inputs)
    for _ in range(args.repeats):
        for name, fn in fns.items():
            times[name].append(timed(fn, inputs))
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"forward + backward, median of {args.repeats}:")
    for name, value in med.items():
        print(f"  {name:10s} {1000 * value:8.1f} ms")
    print(f"  toolkit / reference = {med['toolkit'] / med['reference']:.2f}")


if __name__ == "__main__":
    main()
