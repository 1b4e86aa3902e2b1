"""Reproducible experiments on the synthetic world: ``python -m selfsup_geo.benchmark ablation [options]``.

The ablation checks the paper's claims (Tables I and II) where exact ground truth exists: it trains the loss
configurations ``baseline`` (Stereo + Inv. Depth Smoothness), ``stereo_normal`` and ``full`` (Stereo + Normal +
Temporal) with the same nets, data, optimiser and number of steps, for several seeds, evaluates the FINAL weights
of each run on the held-out synthetic test split (metric depth, no median scaling, 80 m cap; normals of NormalNet
and normals computed from the predicted depth), and writes the tables with mean and spread over seeds, plus the
paired differences (same seed = same initialisation and data order) against the baseline.

    python -m selfsup_geo.benchmark ablation                 # 3 seeds x 3 losses, ~15 min per run on 2 CPU cores
    python -m selfsup_geo.benchmark ablation --quick         # a few minutes per run
    python -m selfsup_geo.benchmark ablation --steps 300 --size 96x320 --seeds 0 1 2 -- data.num_test=100

Every run has its own directory under ``--out``; a run whose ``test_metrics.json`` exists is not repeated, so an
interrupted ablation continues where it stopped. Extra Hydra overrides after ``--`` apply to every run.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch

LOSSES = ("baseline", "stereo_normal", "full")
LOSS_LABELS = {"baseline": "Stereo + Inv.Depth.Smoothness", "stereo_normal": "Stereo + Normal",
               "full": "Stereo + Normal + Temporal"}
# Depth columns of Table I (lower is better for the first four, higher for the accuracies).
TABLE_I = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
TABLE_II = ("mean", "median", "a11", "a22", "a30")
HIGHER_IS_BETTER = {"a1", "a2", "a3", "a11", "a22", "a30"}


@dataclass(frozen=True)
class Budget:
    """What every configuration of one ablation gets."""

    steps: int
    height: int
    width: int
    batch_size: int
    num_test: int

    def overrides(self) -> list[str]:
        milestone = max(1, int(0.8 * self.steps))  # lr / 10 for the last fifth, as the paper's plateau drop
        return [f"trainer.max_steps={self.steps}", f"trainer.val_check_interval={max(1, self.steps // 3)}",
                f"data.height={self.height}", f"data.width={self.width}", f"data.batch_size={self.batch_size}",
                f"data.num_test={self.num_test}", f"model.scheduler.milestones=[{milestone}]"]


STANDARD = Budget(steps=600, height=128, width=416, batch_size=4, num_test=200)
QUICK = Budget(steps=150, height=96, width=320, batch_size=4, num_test=100)


def run_overrides(loss: str, seed: int, budget: Budget, run_dir: Path, extra: list[str]) -> list[str]:
    """The Hydra overrides of one run: the loss and seed vary, nothing else does (data.seed stays fixed)."""
    return [f"loss={loss}", f"seed={seed}", f"paths.output_dir={run_dir}", *budget.overrides(),
            "validate_untrained=false", "test=false", "callbacks.progress_bar=null",
            "callbacks.model_summary=null", *extra]


def evaluate_on_test_split(module, datamodule, max_batches: int | None = None) -> dict[str, float]:
    """Per-image metrics of ``module`` (final weights) on the synthetic test split, averaged over images."""
    datamodule.setup("test")
    module.eval()
    sums: dict[str, float] = {}
    counts: dict[str, int] = {}
    with torch.no_grad():
        for i, batch in enumerate(datamodule.test_dataloader()):
            if max_batches is not None and i >= max_batches:
                break
            for b in range(batch["image"].shape[0]):
                one = {k: v[b:b + 1] for k, v in batch.items() if torch.is_tensor(v)}
                for k, v in module.geometry_metrics(one).items():
                    sums[k] = sums.get(k, 0.0) + float(v)
                    counts[k] = counts.get(k, 0) + 1
    return {k: sums[k] / counts[k] for k in sorted(sums)}


def run_one(loss: str, seed: int, budget: Budget, run_dir: Path, extra: list[str]) -> dict[str, float]:
    """Train one configuration and evaluate its final weights; cached in ``run_dir/test_metrics.json``."""
    result_file = run_dir / "test_metrics.json"
    if result_file.exists():
        return json.loads(result_file.read_text())
    from hydra.utils import instantiate

    from .config import compose
    from .train import train

    cfg = compose(run_overrides(loss, seed, budget, run_dir, extra))
    start = time.perf_counter()
    train(cfg)
    train_s = time.perf_counter() - start
    from .checkpoint import load_module

    module, _ = load_module(run_dir / "checkpoints" / "last.ckpt")
    metrics = evaluate_on_test_split(module, instantiate(cfg.data))
    metrics.update(train_seconds=train_s, eval_seconds=time.perf_counter() - start - train_s)
    result_file.write_text(json.dumps(metrics, indent=2))
    return metrics


def _mean_std(values: list[float]) -> tuple[float, float]:
    values = [v for v in values if v is not None and math.isfinite(v)]
    if not values:
        return math.nan, math.nan
    return statistics.fmean(values), (statistics.stdev(values) if len(values) > 1 else 0.0)


def _cell(values: list[float], digits: int = 3) -> str:
    mean, std = _mean_std(values)
    return "n/a" if math.isnan(mean) else f"{mean:.{digits}f} ± {std:.{digits}f}"


def format_tables(results: dict[str, dict[int, dict[str, float]]]) -> str:
    """Markdown tables in the layout of the paper's Tables I and II (mean ± std over seeds), and paired deltas."""
    seeds = sorted({s for runs in results.values() for s in runs})
    lines = [f"Seeds: {', '.join(map(str, seeds))}. Cells: mean ± sample std over seeds.", "",
             "**Table I (depth)** — lower is better for abs_rel..rmse_log, higher for the accuracies", "",
             "| Method | " + " | ".join(TABLE_I) + " |", "|---" * (len(TABLE_I) + 1) + "|"]
    for loss, runs in results.items():
        cells = [_cell([r.get(k) for r in runs.values()]) for k in TABLE_I]
        lines.append(f"| {LOSS_LABELS.get(loss, loss)} | " + " | ".join(cells) + " |")
    lines += ["", "**Table II (normals, degrees / fractions)** — lower is better for mean/median", "",
              "| Method | normals from | " + " | ".join(TABLE_II) + " |", "|---" * (len(TABLE_II) + 2) + "|"]
    for loss, runs in results.items():
        for source, label in (("normals_net", "NormalNet"), ("normals_from_depth", "depth")):
            values = [[r.get(f"{source}_{k}") for r in runs.values()] for k in TABLE_II]
            if all(math.isnan(_mean_std(v)[0]) for v in values):
                continue
            digits = [2, 2, 3, 3, 3]
            cells = [_cell(v, d) for v, d in zip(values, digits)]
            lines.append(f"| {LOSS_LABELS.get(loss, loss)} | {label} | " + " | ".join(cells) + " |")
    if "baseline" in results and len(results) > 1:
        lines += ["", ("**Paired differences against the baseline** (same seed; negative = lower than the baseline; "
                       "`wins` = seeds where the method is better)"), "",
                  "| Method | Δ abs_rel | Δ rmse | Δ a1 | wins abs_rel | Δ normals-from-depth mean (deg) |",
                  "|---|---|---|---|---|---|"]
        base = results["baseline"]
        for loss, runs in results.items():
            if loss == "baseline":
                continue
            common = sorted(set(runs) & set(base))
            d = {k: [runs[s][k] - base[s][k] for s in common if k in runs[s] and k in base[s]]
                 for k in ("abs_rel", "rmse", "a1", "normals_from_depth_mean")}
            wins = sum(runs[s]["abs_rel"] < base[s]["abs_rel"] for s in common)
            lines.append(f"| {LOSS_LABELS.get(loss, loss)} | {_cell(d['abs_rel'])} | {_cell(d['rmse'])} | "
                         f"{_cell(d['a1'])} | {wins}/{len(common)} | {_cell(d['normals_from_depth_mean'], 2)} |")
    net_vs_depth = []
    for loss, runs in results.items():
        diffs = [r["normals_net_mean"] - r["normals_from_depth_mean"] for r in runs.values()
                 if "normals_net_mean" in r and "normals_from_depth_mean" in r]
        if diffs:
            net_vs_depth.append(f"| {LOSS_LABELS.get(loss, loss)} | {_cell(diffs, 2)} | "
                                f"{sum(x < 0 for x in diffs)}/{len(diffs)} |")
    if net_vs_depth:
        lines += ["", "**NormalNet against normals from depth** (same run; negative = NormalNet better)", "",
                  "| Method | Δ mean error (deg) | runs where NormalNet is better |", "|---|---|---|", *net_vs_depth]
    return "\n".join(lines)


def write_results(out: Path, results: dict[str, dict[int, dict[str, float]]], budget: Budget, extra: list[str]) -> str:
    tables = format_tables(results)
    header = (f"Budget per run: {budget.steps} steps, {budget.height}x{budget.width}, batch {budget.batch_size}; "
              f"test split: {budget.num_test} synthetic images; extra overrides: {extra or 'none'}.\n\n")
    (out / "tables.md").write_text(header + tables + "\n")
    (out / "results.json").write_text(json.dumps({"budget": budget.__dict__, "extra": extra, "results": results},
                                                 indent=2))
    keys = sorted({k for runs in results.values() for r in runs.values() for k in r})
    with open(out / "results.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["loss", "seed", *keys])
        for loss, runs in results.items():
            for seed, r in sorted(runs.items()):
                writer.writerow([loss, seed, *(r.get(k, "") for k in keys)])
    return header + tables


def ablation(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m selfsup_geo.benchmark ablation", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help=f"budget {QUICK} instead of {STANDARD}")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--losses", nargs="+", default=list(LOSSES), help="loss configs (conf/loss/*.yaml)")
    parser.add_argument("--steps", type=int, help="optimiser steps per run (overrides the preset)")
    parser.add_argument("--size", help="HxW input size (overrides the preset), e.g. 96x320")
    parser.add_argument("--num-test", type=int, help="test images (overrides the preset)")
    parser.add_argument("--threads", type=int, help="torch threads (default: torch's choice)")
    parser.add_argument("--out", type=Path, default=Path("outputs/benchmark/ablation"))
    parser.add_argument("overrides", nargs="*", help="Hydra overrides for every run (after --)")
    args = parser.parse_args(argv)
    budget = QUICK if args.quick else STANDARD
    if args.steps is not None:
        budget = Budget(args.steps, budget.height, budget.width, budget.batch_size, budget.num_test)
    if args.size:
        try:
            h, w = (int(x) for x in args.size.lower().split("x"))
        except ValueError:
            parser.error(f"--size must be HxW, e.g. 96x320, got {args.size!r}")
        budget = Budget(budget.steps, h, w, budget.batch_size, budget.num_test)
    if args.num_test is not None:
        budget = Budget(budget.steps, budget.height, budget.width, budget.batch_size, args.num_test)
    if args.threads:
        torch.set_num_threads(args.threads)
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
            write_results(args.out, results, budget, list(args.overrides))
    print(write_results(args.out, results, budget, list(args.overrides)))
    return 0


COMMANDS = {"ablation": ablation}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in COMMANDS:
        print(f"usage: python -m selfsup_geo.benchmark {{{','.join(COMMANDS)}}} [options]  (see --help)",
              file=sys.stderr)
        return 2
    return COMMANDS[argv[0]](argv[1:])


if __name__ == "__main__":
    sys.exit(main())
