"""Per-round rates of ``bench_renderer_speedup.py`` outputs, as one CSV and one PNG (old and new tree per round, and
each round's paired new / old ratio, the 3x goal of issue 14 drawn in).

    python benchmarks/renderer_speedup_report.py docs/bench_render_kernels_all_2026-12-25/speedup_361fa61_9_rounds.txt \\
        --out docs/renderer_speedup_2026-12-25.csv

Reads every ``<size> <what> ... (wall per round: old [...], new [...])`` line; the PNG goes to docs/images/ under the
CSV's name.
"""

from __future__ import annotations

import argparse
import ast
import csv
import re
from pathlib import Path

LINE = re.compile(r"^(\d+x\d+) (\w+)\s.*\(wall per round: old (\[.*?\]), new (\[.*?\])\)")


def parse(path: Path) -> list[dict[str, object]]:
    rows = []
    for line in path.read_text().splitlines():
        if m := LINE.match(line):
            old, new = ast.literal_eval(m.group(3)), ast.literal_eval(m.group(4))
            for r, (o, n) in enumerate(zip(old, new)):
                rows.append({"run": path.stem, "size": m.group(1), "what": m.group(2), "round": r,
                             "old_samples_per_s": o, "new_samples_per_s": n, "ratio": round(n / o, 3)})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("outputs", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, required=True, help="CSV path")
    args = parser.parse_args()
    rows = [row for path in args.outputs for row in parse(path)]
    if not rows:
        raise SystemExit(f"no per-round lines in {', '.join(map(str, args.outputs))}")
    with args.out.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted({(r["run"], r["size"], r["what"]) for r in rows})
    fig, axes = plt.subplots(2, len(panels), figsize=(3.2 * len(panels), 5.5), squeeze=False, sharex=True)
    for j, key in enumerate(panels):
        sel = [r for r in rows if (r["run"], r["size"], r["what"]) == key]
        rounds = [r["round"] for r in sel]
        axes[0, j].plot(rounds, [r["old_samples_per_s"] for r in sel], "o-", label="old (361fa61)")
        axes[0, j].plot(rounds, [r["new_samples_per_s"] for r in sel], "o-", label="new")
        axes[0, j].set_title(f"{key[1]} {key[2]}\n{key[0]}", fontsize=8)
        axes[0, j].set_ylim(0, None)
        axes[1, j].plot(rounds, [r["ratio"] for r in sel], "o-", color="k")
        axes[1, j].axhline(3.0, color="r", ls="--", lw=1)
        axes[1, j].set_ylim(0, None)
        axes[1, j].set_xlabel("round")
    axes[0, 0].set_ylabel("samples / s (one core)")
    axes[1, 0].set_ylabel("new / old (red: 3x goal)")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    png = args.out.parent / "images" / (args.out.stem + ".png")
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    print(f"wrote {args.out} ({len(rows)} rows) and {png}")


if __name__ == "__main__":
    main()
