"""Inference latency of DepthNet + NormalNet (what `python -m selfsup_geo.predict` runs per frame).

    python benchmarks/bench_inference.py [--models small paper] [--sizes 128x416 160x608] [--repeats 10]

For each model config and input size: median latency of one image through DepthNet + NormalNet
(torch.inference_mode, eval), frames/s, and the baseline measured in the same run, interleaved: the two
encoders alone, so ``nets / encoders`` is the decoders' and heads' cost on top of the backbones. ``--malloc keep``
(default) sets glibc's malloc as ``predict`` and ``evaluate`` do (``keep_freed_memory: true``,
selfsup_geo/allocator.py); ``default`` leaves glibc's page-faulting defaults (compare in fresh processes).
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from hydra.utils import instantiate

from selfsup_geo.allocator import keep_freed_memory
from selfsup_geo.config import compose
from selfsup_geo.models.common import normalize_image


def median_seconds(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--models", nargs="+", default=["small", "paper"])
    parser.add_argument("--sizes", nargs="+", default=["128x416", "160x608"])
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--malloc", choices=["keep", "default"], default="keep",
                        help="keep: glibc keeps freed memory, as predict and evaluate set it; default: glibc's own")
    args = parser.parse_args()
    kept = args.malloc == "keep" and keep_freed_memory()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, batch {args.batch}, "
          f"malloc: {'freed memory kept' if kept else 'defaults'}")
    print("| model | size | DepthNet+NormalNet (ms) | frames/s | encoders alone (ms) | nets / encoders |")
    print("|---|---|---|---|---|---|")
    for name in args.models:
        cfg = compose([f"model={name}", "paths.output_dir=/tmp/bench_inference"])
        module = instantiate(cfg.model, loss=instantiate(cfg.loss)).eval()
        depth_net, normal_net = module.depth_net, module.normal_net
        for size in args.sizes:
            h, w = (int(x) for x in size.split("x"))
            image = torch.rand(args.batch, 3, h, w)

            def nets(image=image, depth_net=depth_net, normal_net=normal_net):
                with torch.inference_mode():
                    depth_net(image), normal_net(image)

            def encoders(image=image, depth_net=depth_net, normal_net=normal_net):
                with torch.inference_mode():
                    x = normalize_image(image)
                    depth_net.encoder(x), normal_net.encoder(x)

            t_nets, t_enc = [], []
            for _ in range(3):  # interleave so a busy machine slows both alike
                t_nets.append(median_seconds(nets, max(1, args.repeats // 3)))
                t_enc.append(median_seconds(encoders, max(1, args.repeats // 3)))
            nets_s, enc_s = statistics.median(t_nets), statistics.median(t_enc)
            print(f"| {name} | {h}x{w} | {1000 * nets_s:.1f} | {args.batch / nets_s:.2f} | {1000 * enc_s:.1f} | "
                  f"{nets_s / enc_s:.2f} |", flush=True)


if __name__ == "__main__":
    main()
