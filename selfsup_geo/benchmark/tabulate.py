"""``python -m selfsup_geo.benchmark tabulate``: one report over runs of separate ablations.

Ablations that ran at different times, each into its own ``--out`` (a variant tried later, the seeds of a row run
one invocation each), are tabulated together here, with the same tables, paired differences, CSV and curves as one
ablation writes. A row comes from the runs of a loss directory (``--run NAME=DIR``: ``DIR/seed_<k>/test_metrics.json``
of every seed there) or from a committed per-run CSV (``--csv NAME=FILE:LOSS``: the rows of ``FILE`` whose ``loss`` is
``LOSS``, e.g. ``docs/*.csv`` written by an ablation whose run directories are gone). Both flags repeat, and a
name given more than once gathers the seeds of all its sources into one row. Curves are drawn for the runs that
have directories (their ``learning_curves.csv``).

    python -m selfsup_geo.benchmark tabulate --out outputs/benchmark/merged --reference baseline \\
        --csv baseline=docs/full_si_3000_2026-12-18.csv:tuned_baseline_research \\
        --run fronto_alt=outputs/benchmark/fronto_alt/tuned_full_research --seeds 0
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
from pathlib import Path

from .tables import write_results

__all__ = ["read_csv_runs", "read_run_dir", "tabulate"]


def read_run_dir(loss_dir: Path) -> dict[int, dict[str, float]]:
    """``{seed: metrics}`` of ``loss_dir/seed_<k>/test_metrics.json``."""
    runs = {}
    for seed_dir in sorted(loss_dir.glob("seed_*")):
        result = seed_dir / "test_metrics.json"
        if result.exists() and seed_dir.name[5:].isdigit():
            runs[int(seed_dir.name[5:])] = json.loads(result.read_text())
    if not runs:
        raise FileNotFoundError(f"no seed_<k>/test_metrics.json under {loss_dir} (is it a loss directory of an "
                                f"ablation's --out, and did its runs finish?)")
    return runs


def read_csv_runs(path: Path, loss: str) -> dict[int, dict[str, float]]:
    """``{seed: metrics}`` of the rows of an ablation's per-run CSV whose ``loss`` column is ``loss``."""
    runs = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            if row.get("loss") == loss:
                runs[int(row["seed"])] = {k: float(v) for k, v in row.items()
                                          if k not in ("loss", "seed") and v not in ("", None)}
    if not runs:
        raise ValueError(f"{path} has no rows with loss {loss!r}")
    return runs


def _name_and_value(spec: str, flag: str) -> tuple[str, str]:
    name, sep, value = spec.partition("=")
    if not sep or not name or not value:
        raise argparse.ArgumentTypeError(f"{flag} takes NAME=..., got {spec!r}")
    return name, value


def tabulate(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m selfsup_geo.benchmark tabulate", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True, help="where tables.md, results.csv and curves.png go")
    parser.add_argument("--run", action="append", default=[], metavar="NAME=DIR",
                        help="a row from the runs of a loss directory (repeatable, in table order)")
    parser.add_argument("--csv", action="append", default=[], metavar="NAME=FILE:LOSS",
                        help="a row from a per-run CSV (repeatable; rows from --csv come before those from --run)")
    parser.add_argument("--seeds", type=int, nargs="+", help="keep only these seeds (default: every seed found)")
    parser.add_argument("--reference", help="the row the paired differences are taken against (default: the first)")
    parser.add_argument("--header", default="", help="a line above the tables (the budget, say)")
    args = parser.parse_args(argv)
    results: dict[str, dict[int, dict[str, float]]] = {}
    sources: dict[str, list[str]] = {}
    seed_dirs: dict[str, dict[int, Path]] = {}  # the runs with a directory, for the curves
    try:
        for spec in args.csv:
            name, value = _name_and_value(spec, "--csv")
            file, sep, loss = value.rpartition(":")
            if not sep:
                parser.error(f"--csv takes NAME=FILE:LOSS, got {spec!r}")
            runs = read_csv_runs(Path(file), loss)
            results.setdefault(name, {}).update(runs)
            sources.setdefault(name, []).append(f"{file} ({loss}), seeds {', '.join(map(str, sorted(runs)))}")
        for spec in args.run:
            name, value = _name_and_value(spec, "--run")
            runs = read_run_dir(Path(value))
            results.setdefault(name, {}).update(runs)
            seed_dirs.setdefault(name, {}).update({seed: Path(value) / f"seed_{seed}" for seed in runs})
            sources.setdefault(name, []).append(f"{value}, seeds {', '.join(map(str, sorted(runs)))}")
    except (FileNotFoundError, ValueError, argparse.ArgumentTypeError) as err:
        parser.error(str(err))
    if not results:
        parser.error("name at least one row with --run or --csv")
    if args.seeds is not None:
        results = {name: {s: r for s, r in runs.items() if s in args.seeds} for name, runs in results.items()}
    if args.reference is not None and args.reference not in results:
        parser.error(f"--reference {args.reference!r} must be one of the rows {list(results)}")
    args.out.mkdir(parents=True, exist_ok=True)
    for name, dirs in seed_dirs.items():  # the curves are read from <out>/<name>/seed_<k>: links to the runs
        row_dir = args.out / name
        row_dir.mkdir(exist_ok=True)
        for seed, run_dir in dirs.items():
            link = row_dir / f"seed_{seed}"
            if link.is_symlink():
                link.unlink()
            if not link.exists():
                link.symlink_to(os.path.relpath(run_dir.resolve(), row_dir.resolve()), target_is_directory=True)
    header = (args.header + "\n\n" if args.header else "") + "Rows: " + "; ".join(
        f"{name} ({'; '.join(sources[name])})" for name in results) + ".\n\n"
    print(write_results(args.out, results, header, [], args.reference))
    bad = [name for name, runs in results.items() if not runs or any(not math.isfinite(r.get("abs_rel", math.nan))
                                                                     for r in runs.values())]
    return 1 if bad else 0
