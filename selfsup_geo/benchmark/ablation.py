"""The ablation: ``python -m selfsup_geo.benchmark ablation [options]``.

The ablation checks the paper's claims (Tables I and II) where exact ground truth exists: it trains the loss
configurations ``baseline`` (Stereo + Inv. Depth Smoothness), ``stereo_normal`` and ``full`` (Stereo + Normal +
Temporal) with the same nets, data, optimiser and number of steps, for several seeds, evaluates the FINAL weights
of each run on the held-out synthetic test split (metric depth, no median scaling, 80 m cap; normals of NormalNet
and normals computed from the predicted depth), and writes the tables with mean and spread over seeds, plus the
paired differences (same seed = same initialisation and data order) against the baseline.

    python -m selfsup_geo.benchmark ablation                 # 3 seeds x 3 losses, ~15 min per run on 2 CPU cores
    python -m selfsup_geo.benchmark ablation --quick         # a few minutes per run
    python -m selfsup_geo.benchmark ablation --preset research --losses baseline full supervised true_normals \
        photometric_only                                     # the converging preset (experiment=research_cpu), bounds
    python -m selfsup_geo.benchmark ablation --preset research_long --losses tuned_baseline_research \
        tuned_full_research_fronto_alternative_ldn1          # twice the schedule: where the full model leads
    python -m selfsup_geo.benchmark ablation --steps 300 --size 96x320 --seeds 0 1 2 -- data.num_test=100

Any loss config can be a row (``--losses``): the bounds ``supervised``, ``true_normals`` and ``photometric_only``,
and tuned weights written by the weight search (``conf/loss/tuned_*.yaml``). The test split is also scored by
region (low-texture / textured x tilted / fronto-parallel, ``selfsup_geo.eval.regions``), and every run's
validation curves are drawn into ``<out>/curves.png``.

Every run has its own directory under ``--out``; a run whose ``test_metrics.json`` exists is not repeated, so an
interrupted ablation continues where it stopped. Extra Hydra overrides after ``--`` apply to every run.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from .tables import write_results

LOSSES = ("baseline", "stereo_normal", "full")


@dataclass(frozen=True)
class Budget:
    """What every configuration of one ablation gets."""

    steps: int
    height: int
    width: int
    batch_size: int
    num_test: int
    milestones: tuple[float, ...] = (0.8,)  # lr / 10 at these fractions of the steps (the paper's plateau drops)
    val_every: int | None = None  # validation interval (None: a third of the steps)
    experiment: str | None = None  # an experiment preset the budget refines

    def overrides(self) -> list[str]:
        milestones = ",".join(str(max(1, int(f * self.steps))) for f in self.milestones)
        every = self.val_every or max(1, self.steps // 3)
        return [*([f"experiment={self.experiment}"] if self.experiment else []),
                f"trainer.max_steps={self.steps}", f"trainer.val_check_interval={min(every, self.steps)}",
                f"data.height={self.height}", f"data.width={self.width}", f"data.batch_size={self.batch_size}",
                f"data.num_test={self.num_test}", f"model.scheduler.milestones=[{milestones}]"]

    def replace(self, **changes) -> Budget:
        return dataclasses.replace(self, **changes)


STANDARD = Budget(steps=600, height=128, width=416, batch_size=4, num_test=200)
QUICK = Budget(steps=150, height=96, width=320, batch_size=4, num_test=100)
# conf/experiment/research_cpu.yaml: runs that reach a plateau on two cores.
# 1000 test images: at two standard errors of the image-paired difference they resolve 1.5% of abs_rel between two
# runs, 200 resolve 3% (docs/benchmarks.md, "1,000 test images"); scoring them takes about two minutes.
RESEARCH = Budget(steps=3000, height=64, width=208, batch_size=4, num_test=1000, milestones=(0.6, 0.85),
                  val_every=250, experiment="research_cpu")
# conf/experiment/research_cpu_long.yaml: twice the schedule, where the full model's lead over the baseline grows
# from 0-3% to 5.9-8.6% (seeds 0-2; docs/benchmarks.md, "Twice the schedule"); about an hour a full-model run.
RESEARCH_LONG = RESEARCH.replace(steps=6000, experiment="research_cpu_long")
PRESETS = {"standard": STANDARD, "quick": QUICK, "research": RESEARCH, "research_long": RESEARCH_LONG}


def run_overrides(loss: str, seed: int, budget: Budget, run_dir: Path, extra: list[str]) -> list[str]:
    """The Hydra overrides of one run: the loss and seed vary, nothing else does (data.seed stays fixed).

    ``ckpt_path=last``: a run an interrupted ablation left unfinished continues from its ``last.ckpt`` (the same
    steps, data order and RNG states), a fresh one starts from scratch.
    """
    return [f"loss={loss}", f"seed={seed}", f"paths.output_dir={run_dir}", "ckpt_path=last", *budget.overrides(),
            "validate_untrained=false", "test=false", "callbacks.progress_bar=null",
            "callbacks.model_summary=null", *extra]


def per_image_metrics(module, loader, max_images: int | None = None) -> list[dict[str, float]]:
    """``module``'s metrics (:meth:`~selfsup_geo.lightning.SelfSupGeoModule.geometry_metrics`, by region) of every
    image of ``loader``, in order, the first ``max_images`` of them (all when None)."""
    module.eval()
    images: list[dict[str, float]] = []
    with torch.no_grad():
        for batch in loader:
            for b in range(batch["image"].shape[0]):
                if max_images is not None and len(images) >= max_images:
                    return images
                one = {k: v[b:b + 1] for k, v in batch.items() if torch.is_tensor(v)}
                images.append(module.geometry_metrics(one, by_region=True))
    return images


def mean_over_images(images: list[dict[str, float]]) -> dict[str, float]:
    """Per key, the mean over the images that have it (a region an image lacks does not count as zero)."""
    keys = sorted({k for m in images for k in m})
    return {k: sum(m[k] for m in images if k in m) / sum(k in m for m in images) for k in keys}


# The per-image metrics a run's per_image.csv keeps (what image-paired comparisons read).
PER_IMAGE_KEYS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "normals_net_mean", "normals_from_depth_mean")


def write_per_image(path: Path, images: list[dict[str, float]]) -> None:
    """``path`` (a run's ``per_image.csv``): one row per image, :data:`PER_IMAGE_KEYS`."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["image", *PER_IMAGE_KEYS])
        for i, m in enumerate(images):
            writer.writerow([i, *(m.get(k, "") for k in PER_IMAGE_KEYS)])


def evaluate_on_test_split(module, datamodule, max_batches: int | None = None,
                           per_image_csv: Path | None = None) -> dict[str, float]:
    """Per-image metrics of ``module`` (final weights) on the synthetic test split, averaged over images (and
    ``images``, how many, ``split``); each image's also into ``per_image_csv`` when given."""
    datamodule.setup("test")
    loader = datamodule.test_dataloader()
    limit = None if max_batches is None else max_batches * loader.batch_size
    images = per_image_metrics(module, loader, limit)
    if per_image_csv is not None:
        write_per_image(per_image_csv, images)
    return {**mean_over_images(images), "images": len(images), "split": "test"}  # what the means are over


def run_one(loss: str, seed: int, budget: Budget, run_dir: Path, extra: list[str]) -> dict[str, float]:
    """Train one configuration and evaluate its final weights; cached in ``run_dir/test_metrics.json``.

    A run an interrupted ablation left without its ``test_metrics.json`` continues from its ``last.ckpt``.
    """
    result_file = run_dir / "test_metrics.json"
    if result_file.exists():
        return json.loads(result_file.read_text())
    from hydra.utils import instantiate

    from ..checkpoint import load_checkpoint, load_module
    from ..config import compose
    from ..train import train

    cfg = compose(run_overrides(loss, seed, budget, run_dir, extra))
    last = run_dir / "checkpoints" / "last.ckpt"
    resumed_from = int(load_checkpoint(last).get("global_step", 0)) if last.exists() else 0
    start = time.perf_counter()
    train(cfg)
    train_s = time.perf_counter() - start

    module, _ = load_module(run_dir / "checkpoints" / "last.ckpt")
    metrics = evaluate_on_test_split(module, instantiate(cfg.data), per_image_csv=run_dir / "per_image.csv")
    # train_seconds: this invocation's; a resumed run's earlier steps (resumed_from_step of them) are not in it.
    metrics.update(train_seconds=train_s, eval_seconds=time.perf_counter() - start - train_s,
                   resumed_from_step=resumed_from)
    plateau = run_dir / "plateau.json"
    if plateau.exists():
        metrics["val_last_quarter_improvement"] = json.loads(plateau.read_text())["last_quarter_improvement"]
    result_file.write_text(json.dumps(metrics, indent=2))
    return metrics


def ablation(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m selfsup_geo.benchmark ablation", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(PRESETS), default="standard",
                        help=f"budget: standard {STANDARD}; quick {QUICK}; research {RESEARCH}; research_long: "
                             "research at 6000 steps (experiment=research_cpu_long)")
    parser.add_argument("--quick", action="store_true", help="the same as --preset quick")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--losses", nargs="+", default=list(LOSSES), help="loss configs (conf/loss/*.yaml)")
    parser.add_argument("--steps", type=int, help="optimiser steps per run (overrides the preset)")
    parser.add_argument("--size", help="HxW input size (overrides the preset), e.g. 96x320")
    parser.add_argument("--num-test", type=int, help="test images (overrides the preset)")
    parser.add_argument("--threads", type=int, help="torch threads (default: torch's choice)")
    parser.add_argument("--out", type=Path, default=Path("outputs/benchmark/ablation"))
    parser.add_argument("--reference", help="the loss the paired differences are taken against (default: the "
                        "tuned baseline, else baseline)")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides for every run (after --)")
    args = parser.parse_args(argv)
    budget = PRESETS["quick" if args.quick else args.preset]
    if args.steps is not None:
        budget = budget.replace(steps=args.steps)
    if args.size:
        try:
            h, w = (int(x) for x in args.size.lower().split("x"))
        except ValueError:
            parser.error(f"--size must be HxW, e.g. 96x320, got {args.size!r}")
        budget = budget.replace(height=h, width=w)
    if args.num_test is not None:
        budget = budget.replace(num_test=args.num_test)
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.reference is not None and args.reference not in args.losses:
        parser.error(f"--reference {args.reference!r} must be one of --losses {args.losses}")
    args.out.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict[int, dict[str, float]]] = {loss: {} for loss in args.losses}
    for seed in args.seeds:  # seed-major: a partial ablation still compares every loss on the same seeds
        for loss in args.losses:
            run_dir = args.out / loss / f"seed_{seed}"
            print(f"[ablation] {loss} seed {seed} -> {run_dir}", flush=True)
            results[loss][seed] = run_one(loss, seed, budget, run_dir, list(args.overrides))
            r = results[loss][seed]
            print(f"[ablation] {loss} seed {seed}: abs_rel {r['abs_rel']:.4f} "
                  f"normals_from_depth_mean {r.get('normals_from_depth_mean', math.nan):.2f} "
                  f"({r.get('train_seconds', math.nan):.0f} s)", flush=True)
            write_results(args.out, results, _header(budget, args.overrides), list(args.overrides), args.reference)
    print(write_results(args.out, results, _header(budget, args.overrides), list(args.overrides), args.reference))
    paired = write_image_paired(args.out, results, args.reference)
    if paired:
        print("\n" + paired)
    return 0


def write_image_paired(out: Path, results: dict[str, dict[int, dict[str, float]]], reference: str | None) -> str:
    """``<out>/paired_images.md`` and ``.png``: the runs paired image by image against the reference's of the same
    seed (:func:`~selfsup_geo.benchmark.rescore.format_image_paired`), for the runs that wrote ``per_image.csv``
    (those scored since it exists); also appended to ``tables.md``. Empty when there is nothing to pair."""
    from .rescore import format_image_paired, plot_image_paired
    from .tables import _baseline_of

    seeds = {name: [s for s in sorted(runs) if (out / name / f"seed_{s}" / "per_image.csv").exists()]
             for name, runs in results.items()}
    ref = _baseline_of(results, reference)
    names = [name for name in results if seeds[name]]
    if ref is None or not seeds.get(ref) or len(names) < 2:
        return ""
    text = format_image_paired(out, names, seeds, ref)
    (out / "paired_images.md").write_text(text)
    plot_image_paired(out, names, seeds, ref)
    with open(out / "tables.md", "a") as f:
        f.write("\n" + text)
    return text


def _header(budget: Budget, extra: list[str]) -> str:
    return (f"Budget per run: {budget.steps} steps, {budget.height}x{budget.width}, batch {budget.batch_size}, "
            f"lr / 10 at {list(budget.milestones)} of the steps{', preset ' + budget.experiment if budget.experiment else ''}; "
            f"test split: {budget.num_test} synthetic images; extra overrides: {extra or 'none'}.\n\n")


def _tabulate(argv: list[str]) -> int:
    from .tabulate import tabulate

    return tabulate(argv)


def _rescore(argv: list[str]) -> int:
    from .rescore import rescore

    return rescore(argv)


COMMANDS = {"ablation": ablation, "tabulate": _tabulate, "rescore": _rescore}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in COMMANDS:
        print(f"usage: python -m selfsup_geo.benchmark {{{','.join(COMMANDS)}}} [options]  (see --help)",
              file=sys.stderr)
        return 2
    return COMMANDS[argv[0]](argv[1:])


