"""The loss's bilinear samplings of frame t-1: three calls on one grid against one call on the stacked maps.

    python benchmarks/bench_sampling.py [--sizes 128x416 160x608] [--batch 4] [--repeats 9]

L_P's temporal half, L_DC and L_NC all sample frame t-1 at the same pixels p'' (docs/losses.md, "Shared
geometry"): the image (3 channels, data: only the grid gets a gradient), the inverse depth with its validity
(2 channels) and the rotated normals (3 channels), both differentiated. This script times, forward + backward at
one torch thread, CPU time of the process, interleaved rounds and medians:

- ``separate``: three ``geometry.sample`` calls, as the terms make them;
- ``stacked``: one call on the 8 maps concatenated along the channels, split afterwards.

Both give the same values (checked first). The loss breakdown (benchmarks/loss_breakdown.py) named the three
calls on one grid as a possible saving; this is the measurement.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from selfsup_geo.geometry import sample


def make_inputs(batch: int, height: int, width: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    # p'' of a forward motion: a slight zoom about the centre, some pixels landing outside the view.
    v, u = torch.meshgrid(torch.arange(height, dtype=torch.float32), torch.arange(width, dtype=torch.float32),
                          indexing="ij")
    pixels = torch.stack([(u - width / 2) * 0.97 + width / 2, (v - height / 2) * 0.97 + height / 2], -1)
    pixels = (pixels + 0.5 * torch.randn(batch, height, width, 2, generator=g)).requires_grad_()
    image = torch.rand(batch, 3, height, width, generator=g)
    depth = torch.rand(batch, 2, height, width, generator=g).requires_grad_()
    normals = torch.rand(batch, 3, height, width, generator=g).requires_grad_()
    return pixels, image, depth, normals


def separate(pixels, image, depth, normals):
    return sample(image, pixels), sample(depth, pixels), sample(normals, pixels)


def stacked(pixels, image, depth, normals):
    return sample(torch.cat([image, depth, normals], 1), pixels).split([3, 2, 3], 1)


def forward_backward(fn, inputs) -> float:
    start = time.process_time()
    outputs = fn(*inputs)
    sum(o.sum() for o in outputs).backward()
    return time.process_time() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", nargs="+", default=["128x416", "160x608"])
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=9)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print("| size | separate (3 calls) | stacked (1 call) | stacked / separate | max difference |")
    print("|---|---|---|---|---|")
    for size in args.sizes:
        height, width = (int(x) for x in size.split("x"))
        inputs = make_inputs(args.batch, height, width)
        difference = max((a - b).abs().max().item() for a, b in zip(separate(*inputs), stacked(*inputs), strict=True))
        times = {"separate": [], "stacked": []}
        for _ in range(args.repeats):
            for name, fn in (("separate", separate), ("stacked", stacked)):
                times[name].append(forward_backward(fn, inputs))
        sep, stk = (statistics.median(times[k]) * 1e3 for k in ("separate", "stacked"))
        print(f"| {size} | {sep:.1f} ms | {stk:.1f} ms | {stk / sep:.2f} | {difference:.1e} |")


if __name__ == "__main__":
    main()
