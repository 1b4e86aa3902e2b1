"""Synthetic renderer throughput: samples/s of ``SyntheticStreetDataset`` on one CPU core.

A sample is 4 rendered images (stereo pairs at t and t-1) plus depth / normals ground truth, as the trainer gets
it. The baseline, measured in the same run: what a real-data loader does per sample of the same size, decoding
four 8-bit RGB PNGs and one 16-bit depth PNG from disk with OpenCV (``disk/render`` = how many times more
samples/s decoding files gives than rendering them). Run (one core, numpy and torch single-threaded):

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 taskset -c 0 python benchmarks/bench_renderer.py

``--cache``: the render cache instead (``SyntheticStreetDataset(cache_dir=...)``, training defaults: augmentation
and sensor effects on, no right images and no depth and normals at t-1), both codecs, against fresh rendering in the same run (and
fresh rendering of all four views with the truth at t-1, ``prev_stereo=True, prev_ground_truth=True``, the sample
before 2026-12-18): samples/s rendering afresh, filling
the cache (render + encode + write), reading it back from the page cache (warm) and from disk (cold: the files'
pages are dropped first with posix_fadvise), the size of an entry, and the CPU a DataLoader worker spends per
batch (items + collation + the copy into shared memory that hands the batch to the main process), fresh and from
each codec's cache (float images, torch's collation: the state before 2026-12-18), and as training now has it:
raw entries, 8-bit transfer (``deliver_8bit``: bytes handed over) and ``packed_collate`` (one shared-memory buffer
per dtype), plus the main process's ``finish_images`` of the batch, counted as data; and the first pass as training
has it (rendered afresh, 8-bit, packed, finished), both also without the depth and normals at t (``ground_truth=False``,
what ``data.train_ground_truth: auto`` gives a loss that does not read them). The data's CPU is the worker's
plus the main process's receiving of the batch (mapping its shared memory). Rates are per CPU-second of this process (``time.process_time``), so a busy second core does
not skew them; wall times are printed too. The cache lives in a temporary directory under ``--cache-root``
(default: the system's). ``--step`` also times the training step these batches feed, in the same process (the
default trainer config's module, ``loss=full``, torch's default threads, batches from the cache): its CPU and wall
time per batch, against which the data's CPU per batch is printed.

``--kernels``: the training sample (no truth at t, what ``loss=full`` trains on) rendered with the renderer's numba
kernels (``selfsup_geo.kernels``: the noise, the ray cast and the per-hit geometry) against the numpy path,
interleaved, CPU per sample. Until 2026-12-25 the noise was the only one (the flag was ``--noise-kernel``, still
accepted).

``--cast``: the ray cast alone (rectangles, culling, intersections), numpy against the numba kernel, interleaved,
CPU per view, checked byte for byte.

``--views``: the CPU of one rendered view at each size, and its split into a fixed cost per view and a cost per pixel
(``--n`` streets, best of three passes).

``--quantisation``: what rounding the images to 8 bits (as the dataset does, with or without the cache) changes in
their statistics: the left image at t of ``--n`` samples at the first size, as rendered (float) and as delivered.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import time

# Single-threaded numpy BLAS before numpy loads (the renderer is elementwise, but be explicit).
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import tempfile
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import default_collate

from selfsup_geo.data import SyntheticStreetDataset
from selfsup_geo.data.collate import packed_collate

CODECS = ("compressed", "raw")


def samples_per_second(height: int, width: int, n: int, **kwargs) -> float:
    ds = SyntheticStreetDataset("train", n + 1, height, width, **kwargs)
    ds[n]  # warm-up (imports, caches)
    start = time.perf_counter()
    for i in range(n):
        ds[i]
    return n / (time.perf_counter() - start)


def disk_samples_per_second(height: int, width: int, n: int) -> float:
    """Decode 4 RGB PNGs + 1 uint16 PNG per sample (files rendered by the world, so PNG compression is realistic)."""
    sample = SyntheticStreetDataset("train", 1, height, width)[0]
    with tempfile.TemporaryDirectory() as tmp:
        paths = []
        for i, key in enumerate(("image", "image_stereo", "image_prev", "image_prev_stereo")):
            rgb = (sample[key].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
            paths.append(Path(tmp) / f"{i}.png")
            cv2.imwrite(str(paths[-1]), rgb[..., ::-1])
        depth = Path(tmp) / "depth.png"
        cv2.imwrite(str(depth), (sample["depth_gt"][0].numpy() * 256).clip(0, 65535).astype(np.uint16))
        start = time.perf_counter()
        for _ in range(n):
            for p in paths:
                cv2.cvtColor(cv2.imread(str(p), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB).astype(np.float32) / 255
            cv2.imread(str(depth), cv2.IMREAD_UNCHANGED).astype(np.float32) / 256
        return n / (time.perf_counter() - start)


def _timed(fn, n: int) -> tuple[float, float]:
    """(CPU seconds, wall seconds) of ``fn(i)`` for i in range(n)."""
    cpu, wall = time.process_time(), time.perf_counter()
    for i in range(n):
        fn(i)
    return time.process_time() - cpu, time.perf_counter() - wall


def _drop_page_cache(directory: Path) -> None:
    for path in directory.glob("*.zip"):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
        finally:
            os.close(fd)


def _loader_cpu(ds: SyntheticStreetDataset, n: int, batch: int, collate_fn=None) -> tuple[float, float]:
    """CPU seconds of one DataLoader worker (not persistent: its time is the children's once it has exited) and of
    this process receiving the batches, over the first ``n`` samples in batches of ``batch``."""
    loader = torch.utils.data.DataLoader(torch.utils.data.Subset(ds, range(n)), batch_size=batch, num_workers=1,
                                         collate_fn=collate_fn)  # fmt: skip
    before, main = resource.getrusage(resource.RUSAGE_CHILDREN), time.process_time()
    for _ in loader:
        pass
    main = time.process_time() - main
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime, main


def _loader_cpu_per_batch(ds: SyntheticStreetDataset, n: int, batch: int, collate_fn=None) -> float:
    """CPU seconds the data costs per batch, as in training: a live DataLoader worker's (the items, collation into
    shared memory, the hand-over) plus the main process's (receiving the batch: mapping its shared memory); the
    start-up is taken out as the difference of a pass over ``n`` samples and a pass over one batch."""
    (w1, m1), (w0, m0) = _loader_cpu(ds, n, batch, collate_fn), _loader_cpu(ds, batch, batch, collate_fn)
    return (w1 + m1 - w0 - m0) / (n // batch - 1)


def cache_mode(height: int, width: int, n: int, batch: int, cache_root: str | None, step_steps: int,
               repeats: int = 1) -> None:
    # The training split's defaults: augmentation, sensor effects, no right images and no truth at t-1
    # (data.prev_stereo, data.prev_ground_truth)
    options = {"augment": True, "sensor_effects": True, "prev_stereo": False, "prev_ground_truth": False}
    fresh = SyntheticStreetDataset("train", n + 1, height, width, **options)
    four_views = SyntheticStreetDataset("train", n + 1, height, width,
                                        **{**options, "prev_stereo": True, "prev_ground_truth": True})
    fresh[n], four_views[n]  # warm-up
    rows, sizes, cached = {"fresh render": _timed(lambda i: fresh[i], n)}, {}, {}
    rows["fresh, four views"] = _timed(lambda i: four_views[i], n)
    batches = [list(range(b, b + batch)) for b in range(0, n - batch + 1, batch)]
    per_batch = {}
    if cache_root is not None:
        Path(cache_root).mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=cache_root, prefix="render_cache_bench_") as tmp:
        for codec in CODECS:
            ds = cached[codec] = SyntheticStreetDataset("train", n + 1, height, width, cache_dir=tmp,
                                                        cache_codec=codec, **options)  # fmt: skip
            rows[f"{codec}: fill (miss)"] = _timed(lambda i, ds=ds: ds[i], n)
            rows[f"{codec}: warm"] = _timed(lambda i, ds=ds: ds[i], n)
            _drop_page_cache(ds.cache.directory)
            rows[f"{codec}: cold"] = _timed(lambda i, ds=ds: ds[i], n)
        rows["fresh render, again"] = _timed(lambda i: fresh[i], n)
        rows["fresh, four views, again"] = _timed(lambda i: four_views[i], n)
        for codec in CODECS:
            ds = cached[codec]
            rows[f"{codec}: warm, again"] = _timed(lambda i, ds=ds: ds[i], n)
            sizes[codec] = np.mean([p.stat().st_size for p in ds.cache.directory.glob("*.zip")])
        # 8-bit transfer (data.transfer_8bit): the raw entries above, images handed over as bytes with their colour
        # map; the main process then finishes them (on a GPU that runs on the device), counted as data here too
        eight_bit = SyntheticStreetDataset("train", n + 1, height, width, cache_dir=tmp, cache_codec="raw",
                                           deliver_8bit=True, **options)  # fmt: skip
        # The first pass as training has it: rendered afresh, handed over as 8-bit packed batches, then finished
        fresh_8bit = SyntheticStreetDataset("train", n + 1, height, width, deliver_8bit=True, **options)
        # ... and without the truth at t, which the default loss does not read (data.train_ground_truth: auto)
        lean = {**options, "ground_truth": False}
        raw_lean = SyntheticStreetDataset("train", n + 1, height, width, cache_dir=tmp, cache_codec="raw",
                                          deliver_8bit=True, **lean)  # fmt: skip
        rows["raw, no truth at t: fill (miss)"] = _timed(lambda i: raw_lean[i], n)
        sizes["raw, no truth at t"] = np.mean([p.stat().st_size for p in raw_lean.cache.directory.glob("*.zip")])
        fresh_lean = SyntheticStreetDataset("train", n + 1, height, width, deliver_8bit=True, **lean)
        loaders = [(name, ds, None) for name, ds in (("fresh", fresh), ("fresh four views", four_views),
                                                     *cached.items(), ("raw 8-bit", eight_bit))]
        loaders += [("raw 8-bit packed", eight_bit, packed_collate), ("fresh 8-bit packed", fresh_8bit, packed_collate),
                    ("raw 8-bit packed, no truth at t", raw_lean, packed_collate),
                    ("fresh 8-bit packed, no truth at t", fresh_lean, packed_collate)]
        passes = {name: [] for name, _, _ in loaders}
        for _ in range(repeats):  # interleaved, so a machine that gets busier or quieter affects all alike
            for name, ds, collate_fn in loaders:
                passes[name].append(_loader_cpu_per_batch(ds, n, batch, collate_fn))
        per_batch = {name: float(np.median(t)) for name, t in passes.items()}
        finish = _finish_cpu_per_batch(eight_bit, batches)
        for name in ("raw 8-bit packed", "fresh 8-bit packed", "raw 8-bit packed, no truth at t",
                     "fresh 8-bit packed, no truth at t"):
            per_batch[f"{name} + finish"] = per_batch.pop(name) + finish[0]
        step = _step_seconds(cached["raw"], batches, step_steps) if step_steps else None
    fresh_rate = 2 * n / (rows["fresh render"][0] + rows["fresh render, again"][0])
    print(f"\n{height}x{width}, augment + sensor effects, {n} samples, one core")
    for name, (cpu, wall) in rows.items():
        rate = n / cpu
        print(f"  {name:31}: {rate:7.1f} samples/CPU-s ({1e3 * cpu / n:6.1f} ms CPU, {1e3 * wall / n:6.1f} ms wall"
              f" per sample); x{rate / fresh_rate:5.1f} fresh")
    for codec, size in sizes.items():
        print(f"  {codec} entry: {size / 1e6:.3f} MB per sample; the default splits (2000 + 64 + 200 samples): "
              f"{size * 2264 / 1e9:.2f} GB")
    print(f"  data CPU per batch of {batch} (worker: items, collation into shared memory, hand-over; main process: "
          f"receiving it): "
          + ", ".join(f"{name} {1e3 * t:.1f} ms" for name, t in per_batch.items())
          + f" (fresh / four views x{per_batch['fresh'] / per_batch['fresh four views']:.2f}, "
          f"fresh / raw x{per_batch['fresh'] / per_batch['raw']:.1f}, "
          f"compressed / raw x{per_batch['compressed'] / per_batch['raw']:.1f}, "
          f"raw / raw 8-bit packed + finish x{per_batch['raw'] / per_batch['raw 8-bit packed + finish']:.2f}; "
          f"medians of {repeats} passes)")
    print(f"  finishing a batch of 8-bit images in the main process (finish_images, {finish[1]} threads): "
          f"{1e3 * finish[0]:.1f} ms CPU")
    if step is not None:
        step_cpu, step_wall, threads = step
        print(f"  training step of batch {batch} (compute, {threads} threads): {step_cpu:.3f} s CPU, "
              f"{step_wall:.3f} s wall")
        for name, t in per_batch.items():
            print(f"    data {name:10}: {t / step_cpu:6.1%} of the step's CPU, {t / step_wall:6.1%} of its wall time")


def _finish_cpu_per_batch(ds: SyntheticStreetDataset, batches: list[list[int]]) -> tuple[float, int]:
    """(median CPU seconds, threads) of ``finish_images`` on collated 8-bit batches of ``ds`` in this process, at
    the thread count the training step runs with."""
    from selfsup_geo.data import finish_images

    collated = [default_collate([ds[i] for i in b]) for b in batches]
    threads, step_threads = torch.get_num_threads(), os.cpu_count() or 1
    torch.set_num_threads(step_threads)
    try:
        finish_images(collated[0])  # warm-up
        times = []
        for batch in collated:
            cpu = time.process_time()
            finish_images(batch)
            times.append(time.process_time() - cpu)
    finally:
        torch.set_num_threads(threads)
    return float(np.median(times)), step_threads


def _step_seconds(ds: SyntheticStreetDataset, batches: list[list[int]], steps: int) -> tuple[float, float, int]:
    """(CPU, wall) seconds and the thread count of a training step (forward, loss, backward, Adam) on batches of ``ds``: medians of
    ``steps`` steps after one warm-up, at torch's default thread count (restored after the one-thread data)."""
    from hydra.utils import instantiate

    from selfsup_geo.config import compose

    h, w = ds.height, ds.width
    cfg = compose(["paths.output_dir=/tmp/bench_renderer_step", "loss=full", f"data.height={h}", f"data.width={w}"])
    model = instantiate(cfg.model, loss=instantiate(cfg.loss))
    optimizer = model.configure_optimizers()
    optimizer = optimizer["optimizer"] if isinstance(optimizer, dict) else optimizer
    threads, step_threads = torch.get_num_threads(), os.cpu_count() or 1
    torch.set_num_threads(step_threads)
    try:
        times = []
        for k in range(steps + 1):
            batch = default_collate([ds[i] for i in batches[k % len(batches)]])
            cpu, wall = time.process_time(), time.perf_counter()
            out = model.compute_loss(batch, model.predict_geometry(batch))
            optimizer.zero_grad()
            out.total.backward()
            optimizer.step()
            if k:
                times.append((time.process_time() - cpu, time.perf_counter() - wall))
    finally:
        torch.set_num_threads(threads)
    return float(np.median([t[0] for t in times])), float(np.median([t[1] for t in times])), step_threads


def _stats(image: np.ndarray, valid: np.ndarray) -> dict[str, float]:
    """Mean, std, mean gradient magnitude and low-texture fraction (gradient < 0.005 on valid pixels, docs/data.md)
    of a (3,H,W) image, as tests/test_synthetic_dataset.py measures them."""
    gx = np.abs(image[:, :-1, 1:] - image[:, :-1, :-1]).mean(0)
    gy = np.abs(image[:, 1:, :-1] - image[:, :-1, :-1]).mean(0)
    grad = np.sqrt(gx**2 + gy**2)
    return {"mean": float(image.mean()), "std": float(image.std()), "gradient": float(grad.mean()),
            "low texture": float((grad < 0.005)[valid[:-1, :-1]].mean())}  # fmt: skip


def quantisation_mode(height: int, width: int, n: int) -> None:
    print(f"\n8-bit images against the float renders: left image at t, {n} samples at {height}x{width}, train split")
    for sensor in (False, True):
        ds = SyntheticStreetDataset("train", n, height, width, sensor_effects=sensor)
        rows, errors = {"float": [], "8-bit": []}, []
        for i in range(n):
            world, frame = ds.world(i), ds.frames(i)[0]
            view = world.render(world.camera_pose(frame), ds.K, height, width)
            rendered = ds._sensor(view.image.transpose(2, 0, 1), ds.scene_key(i), frame, 0)
            delivered = ds[i]["image"].numpy()
            assert np.array_equal(np.rint(np.clip(rendered, 0, 1) * 255) / np.float32(255), delivered)
            valid = view.depth > 0
            rows["float"].append(_stats(rendered, valid))
            rows["8-bit"].append(_stats(delivered, valid))
            errors.append(delivered - rendered)
        err = np.stack(errors)
        print(f"  sensor_effects={sensor!s:5}: 8-bit - float: RMS {err.std():.5f}, mean {err.mean():+.1e}, "
              f"max |.| {np.abs(err).max():.5f} (1/255 = {1 / 255:.5f}; noise_std = {ds.noise_std if sensor else 0})")
        for name, values in rows.items():
            means = {k: np.mean([v[k] for v in values]) for k in values[0]}
            print(f"    {name:5}: " + ", ".join(f"{k} {v:.4f}" for k, v in means.items()))


def view_mode(sizes: list[tuple[int, int]], n: int) -> None:
    """CPU per rendered view (``SyntheticWorld.render``, the left camera at t of ``n`` streets, best of three passes)
    at each size, and a least-squares fit ms = fixed + per-pixel * pixels over the sizes."""
    from selfsup_geo.data.synthetic import SyntheticWorld, kitti_intrinsics

    worlds = [SyntheticWorld.for_frames((0, 0, i), [0, -1]) for i in range(n)]
    pixels, ms = [], []
    for H, W in sizes:
        K = kitti_intrinsics(H, W)
        for world in worlds[:2]:  # warm-up
            world.render(world.camera_pose(0), K, H, W)
        passes = []
        for _ in range(3):
            cpu = time.process_time()
            for world in worlds:
                world.render(world.camera_pose(0), K, H, W)
            passes.append((time.process_time() - cpu) / n)
        pixels.append(H * W)
        ms.append(1e3 * min(passes))
        print(f"  {H}x{W}: {ms[-1]:6.2f} ms per view, {1e6 * ms[-1] / (H * W):7.1f} ns per pixel")
    if len(sizes) > 1:
        per_pixel, fixed = np.polyfit(pixels, ms, 1)
        print(f"  fit over the sizes: {fixed:.2f} ms fixed per view + {1e6 * per_pixel:.1f} ns per pixel")


def cast_mode(sizes, n: int, repeats: int) -> None:
    """The ray cast alone (``raycast._cast``: rectangles, culling, intersections) of the left camera at t of ``n``
    streets, numpy against the numba kernel, interleaved passes (CPU per view, medians of ``repeats``), after
    checking that both give the same rays, depths and primitives byte for byte."""
    from selfsup_geo import kernels
    from selfsup_geo.data.synthetic import SyntheticWorld, kitti_intrinsics
    from selfsup_geo.data.synthetic.raycast import _cast

    worlds = [SyntheticWorld.for_frames((0, 0, i), [0, -1]) for i in range(n)]
    for H, W in sizes:
        K = kitti_intrinsics(H, W)
        views = [(w.primitives, w.camera_pose(0)) for w in worlds]
        outputs = {}
        for backend in ("torch", "numba"):
            with kernels.use_backend(backend):
                outputs[backend] = [_cast(p, T, K, H, W)[1:] for p, T in views]  # warm-up, compiles the kernel
        same = all(a.tobytes() == b.tobytes() for x, y in zip(*outputs.values()) for a, b in zip(x, y))
        times = {"torch": [], "numba": []}
        for _ in range(repeats):
            for backend, passes in times.items():
                with kernels.use_backend(backend):
                    cpu = time.process_time()
                    for p, T in views:
                        _cast(p, T, K, H, W)
                    passes.append(1e3 * (time.process_time() - cpu) / n)
        numpy_ms, numba_ms = float(np.median(times["torch"])), float(np.median(times["numba"]))
        print(f"{H}x{W} ray cast: numpy {numpy_ms:.2f} ms, numba {numba_ms:.2f} ms of CPU per view, numba / numpy "
              f"{numba_ms / numpy_ms:.3f} (medians of {repeats} passes over {n} streets; byte for byte: {same})")


def kernels_mode(sizes, n: int, repeats: int) -> None:
    """The training sample rendered afresh with the renderer's numba kernels (``selfsup_geo.kernels``) and without,
    interleaved pass by pass over the same ``n`` samples (CPU per sample, medians of ``repeats`` passes), after
    checking that both give the same tensors."""
    from selfsup_geo import kernels

    options = {"augment": True, "sensor_effects": True, "prev_stereo": False, "prev_ground_truth": False,
               "ground_truth": False}  # the training sample of data.train_ground_truth: auto under loss=full
    for h, w in sizes:
        ds = SyntheticStreetDataset("train", n + 1, h, w, **options)
        with kernels.use_backend("numba"):
            first = ds[n]  # warm-up (and the kernel's compilation or cache load)
        with kernels.use_backend("torch"):
            same = all(torch.equal(first[k], v) for k, v in ds[n].items() if torch.is_tensor(v))
        times = {"numpy": [], "numba": []}
        for _ in range(repeats):
            for name, backend in (("numpy", "torch"), ("numba", "numba")):
                with kernels.use_backend(backend):
                    cpu, _ = _timed(lambda i, ds=ds: ds[i], n)
                times[name].append(1e3 * cpu / n)
        med = {k: float(np.median(v)) for k, v in times.items()}
        print(f"{h}x{w} training sample: numpy {med['numpy']:.2f} ms, numba kernels {med['numba']:.2f} ms of CPU, "
              f"numba / numpy {med['numba'] / med['numpy']:.3f} (medians of {repeats} passes over {n} samples; "
              f"same tensors: {same})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=40, help="samples per resolution")
    parser.add_argument("--cache", action="store_true", help="the render cache against fresh rendering")
    parser.add_argument("--cache-root", default=None, help="where the temporary cache goes (--cache)")
    parser.add_argument("--batch", type=int, default=4, help="batch size of the per-batch CPU figure (--cache)")
    parser.add_argument("--repeats", type=int, default=1,
                        help="--cache: loader passes per dataset, interleaved; the per-batch figures are their medians")
    parser.add_argument("--sizes", nargs="+", default=["128x416", "160x608"], help="HxW resolutions")
    parser.add_argument("--step", type=int, default=0, metavar="STEPS",
                        help="--cache: also time this many training steps, the data's share of them (0: none)")
    parser.add_argument("--quantisation", action="store_true", help="what the 8-bit images change")
    parser.add_argument("--kernels", "--noise-kernel", action="store_true",
                        help="the training sample with the renderer's numba kernels against numpy (--n, --repeats)")
    parser.add_argument("--cast", action="store_true",
                        help="the ray cast alone, numpy against the numba kernel (--n streets, --repeats)")
    parser.add_argument("--views", action="store_true",
                        help="CPU per rendered view at each size and its fixed / per-pixel split (--n streets)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    print(
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, python {platform.python_version()}"
    )
    sizes = [tuple(int(v) for v in size.split("x")) for size in args.sizes]
    if args.quantisation:
        quantisation_mode(*sizes[0], args.n)
        return
    if args.views:
        view_mode(sizes, args.n)
        return
    if args.cast:
        cast_mode(sizes, args.n, max(args.repeats, 1))
        return
    if args.kernels:
        kernels_mode(sizes, args.n, max(args.repeats, 1))
        return
    if args.cache:
        for h, w in sizes:
            cache_mode(h, w, args.n, args.batch, args.cache_root, args.step, args.repeats)
        return
    for h, w in sizes:
        for augment, sensor in ((False, False), (True, True)):
            rate = samples_per_second(h, w, args.n, augment=augment, sensor_effects=sensor)
            disk = disk_samples_per_second(h, w, args.n)
            print(f"{h}x{w} augment={augment!s:5} sensor_effects={sensor!s:5}: {rate:6.2f} samples/s; "
                  f"decoding the same from PNG files: {disk:6.1f} samples/s (disk/render = {disk / rate:.1f})")


if __name__ == "__main__":
    main()
