"""The data's share of the training step from ``bench_renderer.py --cache --step`` outputs, as one CSV and one PNG.

    python benchmarks/first_pass_report.py --run "2026-12-18=docs/bench_render_prev_stereo_2026-12-18.txt" \\
        --run "2026-12-24=docs/bench_render_2026-12-24.txt" --out docs/first_pass_2026-12-24.csv

Each ``--run`` is ``label=path`` of a saved output. Read per size block: the training step's CPU per batch and every
``data <variant>: <share> of the step's CPU`` line. Writes one CSV row per run, size and variant, and beside it a PNG
of the shares (one panel per size, the 10% and 2% goals of issue 14 drawn in).
"""

from __future__ import annotations

import argparse
import csv
import re
from pathlib import Path

SIZE = re.compile(r"^(\d+x\d+), augment")
STEP = re.compile(r"training step of batch \d+ \(compute, (\d+) threads\): ([\d.]+) s CPU")
SHARE = re.compile(r"^\s+data (.+?)\s*:\s+([\d.]+)% of the step's CPU")


def parse(path: Path) -> list[dict[str, object]]:
    rows, size, step = [], None, None
    for line in path.read_text().splitlines():
        if m := SIZE.match(line):
            size, step = m.group(1), None
        elif m := STEP.search(line):
            step = float(m.group(2))
        elif (m := SHARE.match(line)) and size is not None:
            rows.append({"size": size, "variant": m.group(1), "share_percent": float(m.group(2)), "step_cpu_s": step})
    if not rows:
        raise SystemExit(f"{path}: no 'data ...: ...% of the step's CPU' lines; expected bench_renderer.py --cache "
                         "--step output")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", action="append", required=True, metavar="LABEL=PATH")
    parser.add_argument("--out", type=Path, required=True, help="CSV path; the PNG goes beside it")
    parser.add_argument("--variants", nargs="+", help="plot only these variants (the CSV has all)")
    args = parser.parse_args()
    rows = []
    for run in args.run:
        label, sep, path = run.partition("=")
        if not sep:
            raise SystemExit(f"--run {run!r}: expected LABEL=PATH")
        rows += [{"run": label, **row} for row in parse(Path(path))]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with open(args.out, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["run", "size", "variant", "share_percent", "step_cpu_s"])
        writer.writeheader()
        writer.writerows(rows)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sizes = list(dict.fromkeys(r["size"] for r in rows))
    fig, axes = plt.subplots(1, len(sizes), figsize=(6.5 * len(sizes), 4.8), squeeze=False)
    for ax, size in zip(axes[0], sizes):
        bars = [r for r in rows if r["size"] == size and (not args.variants or r["variant"] in args.variants)]
        labels = [f"{r['run']}: {r['variant']}" for r in bars]
        ax.barh(range(len(bars)), [r["share_percent"] for r in bars], color="tab:blue")
        for i, r in enumerate(bars):
            ax.text(r["share_percent"] + 0.2, i, f"{r['share_percent']:.1f}%", va="center", fontsize=8)
        ax.set_yticks(range(len(bars)), labels, fontsize=8)
        ax.invert_yaxis()
        for goal, style in ((10, "--"), (2, ":")):
            ax.axvline(goal, color="tab:red", linestyle=style, linewidth=1)
        ax.set_xlabel("data CPU per batch / training step CPU (%)")
        ax.set_title(size, fontsize=10)
    fig.suptitle("The data's CPU per batch against the training step's (red: issue 14's goals, 10% first pass, "
                 "2% from the cache)", fontsize=10)
    fig.tight_layout()
    png = args.out.with_suffix(".png")
    fig.savefig(png, dpi=110)
    print(f"wrote {args.out} ({len(rows)} rows) and {png}")


if __name__ == "__main__":
    main()
