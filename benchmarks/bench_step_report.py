"""Tabulate bench_step.py runs of several commits, run alternately, into a CSV and a PNG of loss alone / step.

    python benchmarks/bench_step_report.py LOG.txt OUT.csv OUT.png

LOG.txt holds bench_step.py's output, each run headed ``=== <tree>[@<commit>] round <n> <clock>`` (a tree path
containing ``loss_base`` is the baseline, 2de2306 in docs/bench_step_loss_2026-12-25.txt). One CSV row per run and
size; the plot shows each size's runs in the order they ran, against the goal of 10%.
"""

from __future__ import annotations

import csv
import re
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

_HEADER = re.compile(r"=== (\S+) round (\d+) (\S+)\n")
_SIZE = re.compile(r"(\d+x\d+), batch.*?\n(.*?)loss alone / step = ([\d.]+)%", re.DOTALL)


def _seconds(section: str, label: str) -> float:
    return float(re.search(label + r"\s+([\d.]+) s", section).group(1))


def parse(text: str) -> list[dict]:
    parts = _HEADER.split(text)[1:]
    rows = []
    for i in range(0, len(parts), 4):
        tree, _, clock, body = parts[i:i + 4]
        code = "2de2306" if "loss_base" in tree else tree.split("@")[-1]
        for match in _SIZE.finditer(body):
            section = match.group(2)
            step, nets = _seconds(section, "step"), _seconds(section, "nets only")
            rows.append({"code": code, "clock": clock, "size": match.group(1), "step_s": step, "nets_only_s": nets,
                         "loss_alone_s": _seconds(section, "loss alone"),
                         "loss_alone_per_step_pct": float(match.group(3)),
                         "step_minus_nets_pct": round(100 * (1 - nets / step), 1)})
    return rows


def main() -> None:
    log, out_csv, out_png = sys.argv[1:4]
    rows = parse(Path(log).read_text())
    with open(out_csv, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    codes = list(dict.fromkeys(r["code"] for r in rows))
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for ax, size in zip(axes, ("128x416", "160x608"), strict=True):
        in_size = [r for r in rows if r["size"] == size]
        for code in codes:
            points = [(i + 1, r["loss_alone_per_step_pct"]) for i, r in enumerate(in_size) if r["code"] == code]
            ax.plot(*zip(*points, strict=True), "o-", label=f"{code}: loss alone / step")
        ax.axhline(10, color="tab:red", ls="--", lw=1, label="goal 10%")
        ax.set_title(f"{size}, batch 4, 2 threads")
        ax.set_xlabel("process, in the order run (old and new alternate)")
        ax.set_ylabel("%")
        ax.set_ylim(0, max(18, 2 + max(r["loss_alone_per_step_pct"] for r in in_size)))
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    print(f"{len(rows)} rows -> {out_csv}, {out_png}")


if __name__ == "__main__":
    main()
