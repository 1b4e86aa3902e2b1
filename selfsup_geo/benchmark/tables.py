"""The ablation's report: the paper's Tables I and II (mean ± spread over seeds), paired differences against the
baseline, the region table, the learning curves of every run, and the per-run numbers as CSV and JSON."""

from __future__ import annotations

import csv
import json
import math
import statistics
from pathlib import Path

from ..eval.regions import DISTANCE_REGIONS, MOTION_REGIONS, REGIONS
from ..lightning.curves import plot_curves, plot_seed_bands, read_curves

__all__ = ["LOSS_LABELS", "format_tables", "plot_ablation_curves", "write_results"]

LOSS_LABELS = {
    "baseline": "Stereo + Inv.Depth.Smoothness",
    "stereo_normal": "Stereo + Normal",
    "full": "Stereo + Normal + Temporal",
    "photometric_only": "bound: photometric only (floor)",
    "true_normals": "bound: Stereo + L_DN with true normals",
    "supervised": "bound: supervised (ground truth)",
    # beyond the paper: the planar (second-order) prior, alone in place of the smoothness, and added to the full loss
    "tuned_baseline_research_curvature": "Stereo + Inv.Depth.Curvature, tuned (tuned_baseline_research_curvature)",
    "tuned_full_research_curvature": "Stereo + Normal + Temporal + Inv.Depth.Curvature, tuned "
                                     "(tuned_full_research_curvature)",
}
# Depth columns of Table I (lower is better for the first four, higher for the accuracies).
TABLE_I = ("abs_rel", "sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")
TABLE_II = ("mean", "median", "a11", "a22", "a30")
REGION_COLUMNS = ("low_texture_tilted", "low_texture_fronto", "textured_tilted", "textured_fronto",
                  "low_texture", "textured", "tilted", "fronto")
assert set(REGION_COLUMNS) == set(REGIONS)

Results = dict[str, dict[int, dict[str, float]]]


def label(loss: str) -> str:
    if loss in LOSS_LABELS:
        return LOSS_LABELS[loss]
    for prefix, how in (("tuned_", "tuned"), ("searched_", "searched")):
        base = next((k for k in ("baseline", "stereo_normal", "full", "true_normals") if loss.startswith(prefix + k)),
                    None)
        if base:
            return f"{LOSS_LABELS[base]}, {how} ({loss})"
    return loss


def _mean_std(values: list[float]) -> tuple[float, float]:
    values = [v for v in values if v is not None and math.isfinite(v)]
    if not values:
        return math.nan, math.nan
    return statistics.fmean(values), (statistics.stdev(values) if len(values) > 1 else 0.0)


def _cell(values: list[float], digits: int = 3) -> str:
    """``mean ± std`` over seeds; a single seed's value alone (a spread of one run would read as "no spread")."""
    mean, std = _mean_std(values)
    if math.isnan(mean):
        return "n/a"
    if sum(v is not None and math.isfinite(v) for v in values) == 1:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def _baseline_of(results: Results, reference: str | None = None) -> str | None:
    """The row the paired differences are taken against: ``reference`` if given, else a tuned baseline if there is
    one, else the paper's."""
    if reference is not None:
        if reference not in results:
            raise ValueError(f"--reference {reference!r} is not one of the losses {list(results)}")
        return reference
    return next((k for k in results if k.startswith("tuned_baseline")), "baseline" if "baseline" in results else None)


def _paired(runs: dict[int, dict[str, float]], base: dict[int, dict[str, float]], key: str) -> list[float]:
    return [runs[s][key] - base[s][key] for s in sorted(set(runs) & set(base)) if key in runs[s] and key in base[s]]


def format_tables(results: Results, reference: str | None = None) -> str:
    """Markdown tables in the layout of the paper's Tables I and II (mean ± std over seeds), and paired deltas
    against ``reference`` (default: the tuned baseline, else the baseline)."""
    seeds = sorted({s for runs in results.values() for s in runs})
    lines = [f"Seeds: {', '.join(map(str, seeds))}. Cells: mean ± sample std over seeds (one value: one seed).", "",
             "**Table I (depth)** — lower is better for abs_rel..rmse_log, higher for the accuracies", "",
             "| Method | " + " | ".join(TABLE_I) + " |", "|---" * (len(TABLE_I) + 1) + "|"]
    for loss, runs in results.items():
        cells = [_cell([r.get(k) for r in runs.values()]) for k in TABLE_I]
        lines.append(f"| {label(loss)} | " + " | ".join(cells) + " |")
    lines += ["", "**Table II (normals, degrees / fractions)** — lower is better for mean/median", "",
              "| Method | normals from | " + " | ".join(TABLE_II) + " |", "|---" * (len(TABLE_II) + 2) + "|"]
    for loss, runs in results.items():
        for source, name in (("normals_net", "NormalNet"), ("normals_from_depth", "depth")):
            values = [[r.get(f"{source}_{k}") for r in runs.values()] for k in TABLE_II]
            if all(math.isnan(_mean_std(v)[0]) for v in values):
                continue
            cells = [_cell(v, d) for v, d in zip(values, [2, 2, 3, 3, 3])]
            lines.append(f"| {label(loss)} | {name} | " + " | ".join(cells) + " |")
    base_name = _baseline_of(results, reference)
    if base_name and len(results) > 1:
        lines += ["", (f"**Paired differences against {label(base_name)}** (same seed; negative = lower than the "
                       "baseline; `wins` = seeds where the method is better)"), "",
                  "| Method | Δ abs_rel | Δ rmse | Δ a1 | wins abs_rel | Δ normals-from-depth mean (deg) |",
                  "|---|---|---|---|---|---|"]
        base = results[base_name]
        for loss, runs in results.items():
            if loss == base_name:
                continue
            d = {k: _paired(runs, base, k) for k in ("abs_rel", "rmse", "a1", "normals_from_depth_mean")}
            common = sorted(set(runs) & set(base))
            wins = sum(runs[s]["abs_rel"] < base[s]["abs_rel"] for s in common)
            lines.append(f"| {label(loss)} | {_cell(d['abs_rel'])} | {_cell(d['rmse'])} | "
                         f"{_cell(d['a1'])} | {wins}/{len(common)} | {_cell(d['normals_from_depth_mean'], 2)} |")
    net_vs_depth = []
    for loss, runs in results.items():
        diffs = [r["normals_net_mean"] - r["normals_from_depth_mean"] for r in runs.values()
                 if "normals_net_mean" in r and "normals_from_depth_mean" in r]
        if diffs:
            net_vs_depth.append(f"| {label(loss)} | {_cell(diffs, 2)} | {sum(x < 0 for x in diffs)}/{len(diffs)} |")
    if net_vs_depth:
        lines += ["", "**NormalNet against normals from depth** (same run; negative = NormalNet better)", "",
                  "| Method | Δ mean error (deg) | runs where NormalNet is better |", "|---|---|---|", *net_vs_depth]
    lines += format_region_table(results, reference=reference)
    lines += format_region_table(results, MOTION_REGIONS, MOTION_TITLE, reference)
    lines += format_region_table(results, DISTANCE_REGIONS, DISTANCE_TITLE, reference)
    lines += format_normals_by_distance(results)
    return "\n".join(lines)


REGION_TITLE = ("**abs_rel by region** (tilted: true normal > 30° from fronto-parallel; low texture: blurred image "
                "gradient < 0.01 per pixel)")
MOTION_TITLE = "**abs_rel on moving and static pixels** (the moving street: pixels of cars that move on their own)"
DISTANCE_TITLE = "**abs_rel by true distance** (near: closer than 20 m)"


def format_normals_by_distance(results: Results) -> list[str]:
    """Mean normal errors on the near and far pixels, per source: far away a slope is a sub-pixel disparity, so
    the near pixels are where normals can be judged (selfsup_geo.eval.regions)."""
    rows = []
    for loss, runs in results.items():
        for source, name in (("normals_net", "NormalNet"), ("normals_from_depth", "depth")):
            cells = [[r.get(f"{region}_{source}_mean") for r in runs.values()] for region in DISTANCE_REGIONS]
            if not all(math.isnan(_mean_std(c)[0]) for c in cells):
                rows.append(f"| {label(loss)} | {name} | " + " | ".join(_cell(c, 2) for c in cells) + " |")
    if not rows:
        return []
    return ["", "**Normals by true distance** (mean error, degrees; near: closer than 20 m)", "",
            "| Method | normals from | near | far |", "|---|---|---|---|", *rows]


def format_region_table(results: Results, columns: tuple[str, ...] = REGION_COLUMNS,
                        title: str = REGION_TITLE, reference: str | None = None) -> list[str]:
    """abs_rel by region (default: low-texture / textured x tilted / fronto-parallel), and its paired difference."""
    if not any(f"{columns[0]}_abs_rel" in r for runs in results.values() for r in runs.values()):
        return []
    shares = [_mean_std([r.get(f"{c}_fraction") for runs in results.values() for r in runs.values()])[0]
              for c in columns]
    lines = ["", title, "",
             "| Method | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|",
             "| share of pixels | " + " | ".join(f"{x:.3f}" for x in shares) + " |"]
    for loss, runs in results.items():
        lines.append(f"| {label(loss)} | " + " | ".join(_cell([r.get(f"{c}_abs_rel") for r in runs.values()])
                                                        for c in columns) + " |")
    base_name = _baseline_of(results, reference)
    if base_name:
        lines += ["", f"Paired Δ abs_rel by region against {label(base_name)} (negative = better):", "",
                  "| Method | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|"]
        for loss, runs in results.items():
            if loss != base_name:
                cells = [_cell(_paired(runs, results[base_name], f"{c}_abs_rel")) for c in columns]
                lines.append(f"| {label(loss)} | " + " | ".join(cells) + " |")
    return lines


def plot_ablation_curves(out: Path, results: Results) -> Path | None:
    """``<out>/curves.png``: the validation curves, one colour per loss. With one seed per loss, each run's
    curve; with several, the mean over the seeds and their range as a band (one curve per seed would bury the
    comparison under a legend of every run)."""
    groups: dict[str, list[dict[str, list[float]]]] = {}
    for loss in results:
        for seed in sorted(results[loss]):
            csv_path = out / loss / f"seed_{seed}" / "learning_curves.csv"
            if csv_path.exists():
                groups.setdefault(loss, []).append(read_curves(csv_path))
    if not groups:
        return None
    title = f"validation curves, {out}"
    if all(len(runs) == 1 for runs in groups.values()):
        return plot_curves({loss: runs[0] for loss, runs in groups.items()}, out / "curves.png", title=title)
    return plot_seed_bands(groups, out / "curves.png", title=title + " (mean over seeds, band: their range)")


def write_results(out: Path, results: Results, header: str, extra: list[str], reference: str | None = None) -> str:
    tables = format_tables(results, reference)
    (out / "tables.md").write_text(header + tables + "\n")
    (out / "results.json").write_text(json.dumps({"header": header, "extra": extra, "results": results}, indent=2))
    keys = sorted({k for runs in results.values() for r in runs.values() for k in r})
    with open(out / "results.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["loss", "seed", *keys])
        for loss, runs in results.items():
            for seed, r in sorted(runs.items()):
                writer.writerow([loss, seed, *(r.get(k, "") for k in keys)])
    plot_ablation_curves(out, results)
    return header + tables
