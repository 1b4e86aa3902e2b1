"""The main job measured back to back: per-run validation curves, wall and CPU time, as one CSV and one PNG.

    python benchmarks/main_job_report.py --run "old (f328045)=<run dir>" --run "new=<run dir>" \\
        --out docs/main_job_<date>.csv

Each ``--run`` is ``label=run_dir``: a ``python -m selfsup_geo.train`` run directory (its ``csv/metrics.csv``
holds every validation) with, beside it, ``<run_dir>.time``: the output of ``/usr/bin/time -v`` for that command,
from which wall and CPU time (user + system) are read. Writes one CSV row per run and validation (step,
``val/abs_rel``, NormalNet's and the depth's normal error), the run's test abs_rel and times, and a PNG of the
curves beside the CSV; prints the times and their ratios against the first run.
"""

from __future__ import annotations

import argparse
import csv
import re
from pathlib import Path

import yaml

CURVES = ("val/abs_rel", "val/normals_net_mean", "val/normals_from_depth_mean")


def read_time(path: Path) -> dict[str, float]:
    """Wall and CPU seconds from ``/usr/bin/time -v`` output."""
    text = path.read_text()
    wall = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): ([\d:.]+)", text)
    if wall is None:
        raise SystemExit(f"{path}: no 'Elapsed (wall clock) time' line; expected the output of /usr/bin/time -v")
    seconds = 0.0
    for part in wall.group(1).split(":"):
        seconds = 60 * seconds + float(part)
    cpu = sum(float(re.search(rf"{k} time \(seconds\): ([\d.]+)", text).group(1)) for k in ("User", "System"))
    return {"wall_s": seconds, "cpu_s": cpu}


def read_curve(run_dir: Path) -> list[dict[str, float]]:
    """Every validation row of the run's CSV log (the untrained one at step 0 included)."""
    path = run_dir / "csv" / "metrics.csv"
    if not path.is_file():
        raise SystemExit(f"{path} not found: expected a training run directory with a CSV log")
    rows = []
    for row in csv.DictReader(path.open()):
        if row.get("val/abs_rel"):
            rows.append({"step": int(row["step"]), **{k: float(row[k]) if row.get(k) else float("nan") for k in CURVES}})
    untrained = yaml.safe_load((run_dir / "metrics.yaml").read_text()) if (run_dir / "metrics.yaml").is_file() else {}
    if "untrained/abs_rel" in untrained and all(r["step"] for r in rows):
        rows.insert(0, {"step": 0, **{k: untrained.get(k.replace("val/", "untrained/"), float("nan")) for k in CURVES}})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", action="append", required=True, help="label=run_dir (run_dir.time beside it)")
    parser.add_argument("--out", type=Path, required=True, help="CSV to write; the PNG goes beside it")
    args = parser.parse_args()
    runs = []
    for spec in args.run:
        label, _, run_dir = spec.partition("=")
        run_dir = Path(run_dir)
        metrics = yaml.safe_load((run_dir / "metrics.yaml").read_text())
        runs.append((label, read_curve(run_dir), read_time(Path(f"{run_dir}.time")), metrics.get("test/abs_rel")))
    with args.out.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["run", "step", "val_abs_rel", "val_normals_net_mean", "val_normals_from_depth_mean",
                         "test_abs_rel", "wall_s", "cpu_s"])
        for label, curve, times, test in runs:
            for row in curve:
                writer.writerow([label, row["step"], *(row[k] for k in CURVES), test, times["wall_s"], times["cpu_s"]])
    base = runs[0][2]
    for label, curve, times, test in runs:
        print(f"{label}: wall {times['wall_s']:.0f} s ({times['wall_s'] / base['wall_s']:.3f}x), CPU {times['cpu_s']:.0f} s "
              f"({times['cpu_s'] / base['cpu_s']:.3f}x), final val/abs_rel {curve[-1]['val/abs_rel']:.4f}, test {test}")

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for label, curve, times, _ in runs:
        steps = [r["step"] for r in curve]
        axes[0].plot(steps, [r["val/abs_rel"] for r in curve], "o-", label=f"{label} ({times['wall_s'] / 60:.1f} min)")
        for key, style, name in ((CURVES[1], "o--", "NormalNet"), (CURVES[2], "o:", "from depth")):
            axes[1].plot(steps, [r[key] for r in curve], style, label=f"{label}: {name}")
    axes[0].set(xlabel="optimiser step", ylabel="val abs_rel")
    axes[1].set(xlabel="optimiser step", ylabel="normal mean error (deg)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("the main job, back to back")
    fig.tight_layout()
    fig.savefig(args.out.with_suffix(".png"), dpi=110)


if __name__ == "__main__":
    main()
