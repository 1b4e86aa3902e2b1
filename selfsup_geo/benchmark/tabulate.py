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
import sys
from pathlib import Path

from .tables import write_results

__all__ = ["mixed_test_sizes", "read_csv_runs", "read_run_dir", "scored_images", "tabulate"]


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
    """``{seed: metrics}`` of the rows of an ablation's per-run CSV whose ``loss`` column is ``loss`` (its numeric
    cells)."""
    runs = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            if row.get("loss") == loss:
                runs[int(row["seed"])] = {k: float(v) for k, v in row.items()
                                          if k not in ("loss", "seed") and _is_number(v)}
    if not runs:
        raise ValueError(f"{path} has no rows with loss {loss!r}")
    return runs


def scored_images(metrics: dict, seed_dir: Path | None = None) -> int | None:
    """How many test images a run's metrics are means over: its ``images`` (rescore, and ablations since
    2026-12-18), else the rows of its ``per_image.csv``, else its ``config_resolved.yaml``'s ``data.num_test``;
    None if none of them says."""
    if metrics.get("images") is not None:
        return int(metrics["images"])
    if seed_dir is None:
        return None
    per_image = seed_dir / "per_image.csv"
    if per_image.exists():
        with open(per_image, newline="") as f:
            return sum(1 for _ in csv.DictReader(f))
    config = seed_dir / "config_resolved.yaml"
    if config.exists():
        from omegaconf import OmegaConf

        num_test = OmegaConf.select(OmegaConf.load(config), "data.num_test")
        return None if num_test is None else int(num_test)
    return None


def mixed_test_sizes(images: dict[str, dict[int, int | None]]) -> str | None:
    """A warning when the rows' runs were scored on different numbers of test images, or None.

    Means over the first 200 and the first 1,000 test images differ by more than the effects compared here
    (docs/benchmarks.md, "1,000 test images"), so such a table's paired differences mix two test splits.
    """
    known = {n for runs in images.values() for n in runs.values() if n is not None}
    if len(known) < 2:
        return None
    parts = []
    for name, runs in images.items():
        by_count: dict[int | None, list[int]] = {}
        for seed, n in sorted(runs.items()):
            by_count.setdefault(n, []).append(seed)
        parts.append(f"{name}: " + ", ".join(f"{'?' if n is None else n} (seeds {', '.join(map(str, s))})"
                                             for n, s in by_count.items()))
    return ("**Warning: the runs were scored on different numbers of test images**, so differences between them "
            "compare different images (rescore them on one split: `python -m selfsup_geo.benchmark rescore`): "
            + "; ".join(parts) + ".")


def _is_number(value: str | None) -> bool:
    """A metric's cell; not an empty one or a text column (a rescored run's ``split``, ``checkpoint``)."""
    try:
        float(value)
    except (TypeError, ValueError):
        return False
    return True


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
    # test images each run's metrics are means over (a run from a CSV has no directory to ask)
    images = {name: {seed: scored_images(r, seed_dirs.get(name, {}).get(seed)) for seed, r in runs.items()}
              for name, runs in results.items()}
    warning = mixed_test_sizes(images)
    if warning:
        print(warning, file=sys.stderr)
        header += warning + "\n\n"
    print(write_results(args.out, results, header, [], args.reference))
    bad = [name for name, runs in results.items() if not runs or any(not math.isfinite(r.get("abs_rel", math.nan))
                                                                     for r in runs.values())]
    return 1 if bad else 0
