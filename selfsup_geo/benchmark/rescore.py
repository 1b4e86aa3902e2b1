"""``python -m selfsup_geo.benchmark rescore``: score finished runs again on another split or more images.

An ablation scores each run's final weights on the first ``num_test`` images of the synthetic test split, and the
runs' validation curves come from the ``num_val`` images of the val split. Effects of a few percent between priors
are of the size of what 64 or 200 images can tell apart, and the two splits can disagree (docs/benchmarks.md).
Since every sample is a pure function of (seed, split, index), a larger split holds the smaller one as its first
images, so a run can be scored again on 1,000 test images, or on the validation images with the test split's
code, without training again:

    python -m selfsup_geo.benchmark rescore --out outputs/benchmark/rescore_test1000 --split test --num 1000 \\
        --run baseline=outputs/benchmark/ablation/tuned_baseline_research \\
        --run full=outputs/benchmark/ablation/tuned_full_research --reference baseline

Each run ``DIR/seed_<k>`` (its ``checkpoints/last.ckpt``) is scored at its own training size and data options and
written to ``<out>/<NAME>/seed_<k>/`` as ``test_metrics.json`` (the ablation's format, so ``tabulate --run`` reads
it; a run already scored is not scored again) and ``per_image.csv``. Beside the ablation's tables (differences
paired by seed), ``<out>/paired_images.md`` pairs the runs of each seed image by image: the mean difference in
abs_rel against the reference with its standard error over the images, and the share of images on which the row is
better. A difference several standard errors from zero is decided by these images for that pair of runs; whether it
holds for other seeds is what the seed-paired table says.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import shutil
import statistics
from pathlib import Path

from .ablation import PER_IMAGE_KEYS, mean_over_images, per_image_metrics, write_per_image
from .tables import write_results

__all__ = ["image_paired_differences", "load_for_scoring", "rescore", "score_run"]

FALLBACK_LOSS = "tuned_full_research"  # uses every input, so every net of a checkpoint runs


def load_for_scoring(checkpoint: Path):
    """The checkpoint's module in eval mode. Scoring does not use the loss, so a checkpoint whose stored loss no
    longer builds (an option renamed since it was trained) gets ``conf/loss/tuned_full_research.yaml`` in its
    place, which asks the nets for everything; its weights load strictly as always."""
    from omegaconf import OmegaConf

    from ..checkpoint import CONFIG_KEY, CheckpointConfigError, load_checkpoint, load_module
    from ..config import CONFIG_DIR

    try:
        return load_module(checkpoint)
    except CheckpointConfigError as err:
        print(f"[rescore] {err}; scoring with loss={FALLBACK_LOSS} in its place (the loss is not used)", flush=True)
    stored = OmegaConf.create(load_checkpoint(checkpoint)[CONFIG_KEY])
    loss = OmegaConf.load(Path(CONFIG_DIR) / "loss" / f"{FALLBACK_LOSS}.yaml")
    module, _ = load_module(checkpoint, {"model": stored.model, "loss": loss})
    return module, stored


def training_progress(checkpoint: Path) -> tuple[int, int | None]:
    """(the checkpoint's step, the run's ``trainer.max_steps`` or None): a periodic ``last.ckpt`` of a run still
    training is not its final weights."""
    from ..checkpoint import CONFIG_KEY, load_checkpoint

    stored = load_checkpoint(checkpoint)
    max_steps = ((stored.get(CONFIG_KEY) or {}).get("trainer") or {}).get("max_steps")
    return int(stored.get("global_step", 0)), (int(max_steps) if max_steps is not None and max_steps > 0 else None)


def score_run(seed_dir: Path, out_dir: Path, split: str, num: int, num_workers: int = 0) -> dict[str, float]:
    """Score ``seed_dir``'s final weights on the first ``num`` images of ``split``; cached in ``out_dir``."""
    result_file = out_dir / "test_metrics.json"
    if result_file.exists():
        return json.loads(result_file.read_text())
    from hydra.utils import instantiate

    checkpoint = seed_dir / "checkpoints" / "last.ckpt"
    module, run_cfg = load_for_scoring(checkpoint)
    data_cfg = run_cfg.data.copy()
    data_cfg[f"num_{split}"] = num
    data_cfg.num_workers = num_workers
    datamodule = instantiate(data_cfg)
    datamodule.setup("test" if split == "test" else "fit")
    loader = datamodule.test_dataloader() if split == "test" else datamodule.val_dataloader()
    images = per_image_metrics(module, loader)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_per_image(out_dir / "per_image.csv", images)
    metrics = mean_over_images(images)
    metrics.update(images=len(images))
    curves = seed_dir / "learning_curves.csv"
    if curves.exists():
        shutil.copyfile(curves, out_dir / "learning_curves.csv")
    tmp = result_file.with_suffix(".tmp")
    tmp.write_text(json.dumps({**metrics, "split": split, "checkpoint": str(checkpoint)}, indent=2))
    tmp.replace(result_file)
    return json.loads(result_file.read_text())


def read_per_image(path: Path, key: str = "abs_rel") -> list[float]:
    with open(path, newline="") as f:
        return [float(row[key]) if row[key] != "" else math.nan for row in csv.DictReader(f)]


def image_paired_differences(row: list[float], reference: list[float]) -> dict[str, float]:
    """Image by image ``row - reference`` over the images both score: mean, standard error, the mean relative to
    the reference's, the median image's relative change ``(row - reference) / reference``, the share of images
    where ``row`` is lower, and the count. The mean is what the tables report; the median image says whether a
    mean change is carried by most images or by a few."""
    pairs = [(a, b) for a, b in zip(row, reference) if math.isfinite(a) and math.isfinite(b)]
    n = len(pairs)
    if n < 2:
        raise ValueError(f"need at least two images scored by both runs, got {n}")
    d = [a - b for a, b in pairs]
    mean = statistics.fmean(d)
    return {"mean": mean, "se": statistics.stdev(d) / math.sqrt(n),
            "relative": mean / statistics.fmean(b for _, b in pairs),
            "median_relative": statistics.median((a - b) / b for a, b in pairs),
            "better": sum(x < 0 for x in d) / n, "n": n}


def format_image_paired(out: Path, names: list[str], seeds: dict[str, list[int]], reference: str,
                        key: str = "abs_rel") -> str:
    lines = [(f"Image-paired differences in {key} against `{reference}` (same seed, same images; mean ± standard "
              f"error over the images, relative to the reference's mean, z = mean / s.e., the median image's relative "
              f"change, share of images where the row is lower):"),
             "", "| row | seed | images | Δ mean ± s.e. | relative | z | median image | images better |",
             "|---|---|---|---|---|---|---|---|"]
    for name in names:
        if name == reference:
            continue
        for seed in seeds[name]:
            if seed not in seeds[reference]:
                continue
            ref = read_per_image(out / reference / f"seed_{seed}" / "per_image.csv", key)
            mine = read_per_image(out / name / f"seed_{seed}" / "per_image.csv", key)
            d = image_paired_differences(mine, ref)
            z = d["mean"] / d["se"] if d["se"] > 0 else math.inf
            lines.append(f"| {name} | {seed} | {d['n']} | {d['mean']:+.4f} ± {d['se']:.4f} | {100 * d['relative']:+.1f}% "
                         f"| {z:+.1f} | {100 * d['median_relative']:+.1f}% | {100 * d['better']:.0f}% |")
    return "\n".join(lines) + "\n"


def write_per_image_table(out: Path, names: list[str], seeds: dict[str, list[int]]) -> Path:
    """``<out>/per_image.csv``: every row's and seed's per-image metrics in one table (row, seed, image, ...), to six
    significant digits."""
    path = out / "per_image.csv"
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["row", "seed", "image", *PER_IMAGE_KEYS])
        for name in names:
            for seed in seeds[name]:
                with open(out / name / f"seed_{seed}" / "per_image.csv", newline="") as g:
                    for r in csv.DictReader(g):
                        writer.writerow([name, seed, r["image"], *(f"{float(r[k]):.6g}" if r.get(k) else ""
                                                                   for k in PER_IMAGE_KEYS)])
    return path


def plot_image_paired(out: Path, names: list[str], seeds: dict[str, list[int]], reference: str,
                      key: str = "abs_rel") -> Path | None:
    """``<out>/paired_images.png``: per row, every image's ``key`` against the reference's (log-log, one colour per
    seed, the diagonal dashed), and the distribution of the relative change image by image with its median and
    the change of the mean marked: a mean carried by a few images shows as a long tail."""
    rows = [n for n in names if n != reference and set(seeds[n]) & set(seeds[reference])]
    if not rows:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(rows), 2, figsize=(11, 4.2 * len(rows)), squeeze=False)
    for (scatter, hist), name in zip(axes, rows):
        changes, mean_changes = [], []
        for k, seed in enumerate(s for s in seeds[name] if s in seeds[reference]):
            ref = read_per_image(out / reference / f"seed_{seed}" / "per_image.csv", key)
            mine = read_per_image(out / name / f"seed_{seed}" / "per_image.csv", key)
            pairs = [(a, b) for a, b in zip(mine, ref) if math.isfinite(a) and math.isfinite(b) and b > 0]
            scatter.scatter([b for _, b in pairs], [a for a, _ in pairs], s=4, alpha=0.4, color=f"C{k}",
                            label=f"seed {seed}")
            changes += [100 * (a - b) / b for a, b in pairs]
            mean_changes.append(100 * image_paired_differences(mine, ref)["relative"])
        scatter.plot([0.03, 3], [0.03, 3], "k--", lw=0.8)
        scatter.set(xscale="log", yscale="log", xlabel=f"{reference}: {key} per image", ylabel=f"{name}: {key}",
                    title=f"{name} against {reference}, image by image")
        scatter.legend(fontsize=8)
        hist.hist(changes, bins=80, range=(-100, min(max(changes), 200)), color="C7")
        median, mean_change = statistics.median(changes), statistics.fmean(mean_changes)
        hist.axvline(median, color="C0", label=f"median image {median:+.1f}%")
        hist.axvline(mean_change, color="C3", label=f"change of the mean {mean_change:+.1f}%")
        hist.axvline(0, color="k", lw=0.8)
        hist.set(xlabel=f"relative change of {key}, % per image (all seeds)", ylabel="images",
                 title="image by image")
        hist.legend(fontsize=8)
    fig.tight_layout()
    path = out / "paired_images.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _name_and_dir(spec: str) -> tuple[str, Path]:
    name, sep, value = spec.partition("=")
    if not sep or not name or not value:
        raise argparse.ArgumentTypeError(f"--run takes NAME=DIR, got {spec!r}")
    return name, Path(value)


def rescore(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m selfsup_geo.benchmark rescore", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--run", action="append", default=[], type=_name_and_dir, metavar="NAME=DIR",
                        help="a row: a loss directory of an ablation's --out (its seed_<k> runs); repeatable")
    parser.add_argument("--split", choices=("test", "val"), default="test")
    parser.add_argument("--num", type=int, required=True, help="images: the first NUM of the split")
    parser.add_argument("--seeds", type=int, nargs="+", help="only these seeds (default: every seed_<k> found)")
    parser.add_argument("--reference", help="the row differences are taken against (default: the first)")
    parser.add_argument("--workers", type=int, default=0, help="data loader workers")
    parser.add_argument("--allow-unfinished", action="store_true",
                        help="also score a run whose last.ckpt is short of its trainer.max_steps")
    args = parser.parse_args(argv)
    if not args.run:
        parser.error("name at least one row with --run NAME=DIR")
    if args.num < 2:
        parser.error(f"--num must be at least 2, got {args.num}")
    names = [name for name, _ in args.run]
    if len(set(names)) != len(names):
        parser.error(f"--run names must be distinct, got {names}")
    reference = args.reference or names[0]
    if reference not in names:
        parser.error(f"--reference {reference!r} must be one of the rows {names}")
    results: dict[str, dict[int, dict[str, float]]] = {}
    seeds: dict[str, list[int]] = {}
    for name, loss_dir in args.run:
        found = sorted(int(d.name[5:]) for d in loss_dir.glob("seed_*") if d.name[5:].isdigit()
                       and (d / "checkpoints" / "last.ckpt").exists())
        found = [s for s in found if args.seeds is None or s in args.seeds]
        for seed in list(found):
            if (args.out / name / f"seed_{seed}" / "test_metrics.json").exists():
                continue
            step, max_steps = training_progress(loss_dir / f"seed_{seed}" / "checkpoints" / "last.ckpt")
            if max_steps is not None and step < max_steps and not args.allow_unfinished:
                print(f"[rescore] {name} seed {seed}: skipped, still training or stopped early (its last.ckpt is "
                      f"at step {step} of {max_steps}; --allow-unfinished scores it)", flush=True)
                found.remove(seed)
        if not found:
            parser.error(f"{loss_dir}: no seed_<k>/checkpoints/last.ckpt{' of seeds ' + str(args.seeds) if args.seeds else ''}")
        seeds[name] = found
        for seed in found:
            print(f"[rescore] {name} seed {seed}: {loss_dir / f'seed_{seed}'} on {args.num} {args.split} images",
                  flush=True)
            results.setdefault(name, {})[seed] = score_run(loss_dir / f"seed_{seed}", args.out / name / f"seed_{seed}",
                                                          args.split, args.num, args.workers)
    header = (f"Final weights scored on the first {args.num} images of the synthetic {args.split} split. Rows: "
              + "; ".join(f"{name} ({loss_dir})" for name, loss_dir in args.run) + ".\n\n")
    text = write_results(args.out, results, header, [], reference)
    paired = format_image_paired(args.out, names, seeds, reference)
    (args.out / "paired_images.md").write_text(paired)
    write_per_image_table(args.out, names, seeds)
    plot_image_paired(args.out, names, seeds, reference)
    print(text + "\n" + paired)
    return 0
