"""Every trial of a weight search (hparams_search=...) as a table, a CSV and a plot of the metric against each weight.

    python benchmarks/sweep_report.py outputs/sweeps/baseline_600 [--out docs/sweep_baseline.csv]

Reads ``<sweep>/trial_*/.hydra/overrides.yaml`` (the weights) and ``<sweep>/trial_*/metrics.yaml`` (the final
``val/abs_rel`` and normal errors); a trial without metrics (still running, or failed) is listed as such. Works on
an interrupted sweep too, where ``optimization_results.yaml`` was never written.
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import yaml

METRICS = ("val/abs_rel", "val/normals_net_mean", "val/normals_from_depth_mean", "train/global_step")


def read_trials(sweep: Path) -> list[dict]:
    trials = []
    for trial in sorted(sweep.glob("trial_*"), key=lambda p: int(p.name.split("_")[1])):
        overrides = yaml.safe_load((trial / ".hydra" / "overrides.yaml").read_text())
        row = {"trial": int(trial.name.split("_")[1])}
        row.update({k: float(v) for k, v in (o.split("=", 1) for o in overrides) if k.endswith(".weight")})
        metrics_file = trial / "metrics.yaml"
        metrics = yaml.safe_load(metrics_file.read_text()) if metrics_file.exists() else {}
        row.update({m: float(metrics.get(m, math.nan)) for m in METRICS})
        row["status"] = "done" if metrics else ("failed" if (trial / "failed.txt").exists() else "unfinished")
        trials.append(row)
    return trials


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sweep", type=Path)
    parser.add_argument("--out", type=Path, help="CSV to write (default: <sweep>/trials.csv); a PNG beside it")
    args = parser.parse_args()
    trials = read_trials(args.sweep)
    if not trials:
        raise SystemExit(f"{args.sweep}: no trial_* folders (is it the sweep directory of hparams_search=...?)")
    weights = [k for k in trials[0] if k.endswith(".weight")]
    out = args.out or args.sweep / "trials.csv"
    with open(out, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(trials[0]))
        writer.writeheader()
        writer.writerows(trials)
    short = [w.removeprefix("loss.terms.").removesuffix(".weight") for w in weights]
    print("| trial | " + " | ".join(short) + " | val abs_rel | NormalNet mean | from-depth mean | status |")
    print("|---" * (len(short) + 5) + "|")
    for t in sorted(trials, key=lambda t: (math.isnan(t["val/abs_rel"]), t["val/abs_rel"])):
        cells = [f"{t[w]:.3g}" for w in weights] + [f"{t[m]:.3f}" for m in METRICS[:3]]
        print(f"| {t['trial']} | " + " | ".join(cells) + f" | {t['status']} |")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(weights), figsize=(4.2 * len(weights), 3.4), squeeze=False)
    done = [t for t in trials if t["status"] == "done"]
    for ax, w, name in zip(axes[0], weights, short):
        ax.scatter([t[w] for t in done], [t["val/abs_rel"] for t in done])
        for t in done:
            ax.annotate(str(t["trial"]), (t[w], t["val/abs_rel"]), fontsize=7)
        ax.set_xscale("log")
        ax.set_xlabel(f"{name} weight")
        ax.set_ylabel("final val abs_rel")
        ax.grid(alpha=0.3)
    fig.suptitle(str(args.sweep), fontsize=9)
    fig.tight_layout()
    fig.savefig(out.with_suffix(".png"), dpi=110)
    print(f"wrote {out} and {out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
