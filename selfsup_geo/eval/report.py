"""Tables in the paper's layout (rich) and the metrics.json / metrics.csv files of an evaluation run."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from rich.console import Console
from rich.table import Table

__all__ = ["PAPER_DEPTH", "PAPER_NORMALS", "render_table", "write_metrics"]

# Zhan et al. 2019, Table I (KITTI Eigen test, Garg crop, 80 m cap, no median scaling) and Table II (stereo 2015,
# 108 images, Garg crop, LiDAR pixels).
# Row names: baseline = Stereo+Inv.Depth.Smoothness, stereo+normal = Stereo+Normal, full = Stereo+Normal+Temporal.
PAPER_DEPTH = {
    "paper baseline": (0.150, 1.409, 5.800, 0.249, 0.800, 0.923, 0.964),
    "paper stereo+normal": (0.135, 1.194, 5.718, 0.237, 0.816, 0.929, 0.968),
    "paper full": (0.133, 1.083, 5.580, 0.229, 0.816, 0.932, 0.971),
}
PAPER_NORMALS = {
    "paper full, NormalNet": (30.23, 19.11, 0.336, 0.551, 0.638),
    "paper full, from depth": (32.01, 20.17, 0.319, 0.534, 0.622),
    "paper baseline, from depth": (36.03, 24.00, 0.283, 0.481, 0.565),
}

# (key in the result, column header); d_k = fraction with max(gt/pred, pred/gt) < 1.25^k.
_DEPTH_COLUMNS = [("abs_rel", "abs_rel"), ("sq_rel", "sq_rel"), ("rmse", "rmse"), ("rmse_log", "rmse_log"),
                  ("a1", "d1"), ("a2", "d2"), ("a3", "d3")]
_NORMAL_COLUMNS = [("mean", "mean"), ("median", "median"), ("a11", "11.25"), ("a22", "22.5"), ("a30", "30")]
_NORMAL_ROWS = {"normalnet": "NormalNet", "from_depth": "from depth"}
# "a±b" columns join a mean and its std.
_POSE_COLUMNS = [("ate_mean±ate_std", "ATE (m)"), ("ate_metric_mean±ate_metric_std", "ATE metric (m)"),
                 ("t_err", "t_err %"), ("r_err", "r_err deg/100m"), ("n_frames", "frames"), ("length_m", "length m")]


def _fmt(value) -> str:
    if isinstance(value, int):
        return str(value)
    return "nan" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:.4g}"


def _cell(metrics: dict, key: str) -> str:
    if "±" in key:
        mean, std = key.split("±")
        return f"{_fmt(metrics.get(mean))} ± {_fmt(metrics.get(std))}"
    return _fmt(metrics.get(key))


def _table(title: str, columns, rows: dict[str, dict], reference: dict[str, tuple] | None = None,
           row_names: dict[str, str] | None = None) -> Table:
    table = Table(title=title)
    table.add_column("")
    for _, header in columns:
        table.add_column(header, justify="right")
    for name, metrics in rows.items():
        table.add_row((row_names or {}).get(name, name), *(_cell(metrics, key) for key, _ in columns))
    for name, values in (reference or {}).items():
        table.add_row(name, *(_fmt(v) for v in values), style="dim")
    return table


def render_table(task: str, result: dict, console: Console | None = None) -> Table:
    """Print the task's table (paper layout, with the paper's numbers below ours) and return it."""
    if task == "depth":
        scaling = "metric (no median scaling)"
        if result["median_scaling"]:
            ratio = result["rows"]["ours"]
            scaling = f"median scaling (ratio {ratio['ratio_median']:.3f} ± {ratio['ratio_std']:.3f})"
        caption = (f"KITTI Eigen test, {result['n_images']} images, {result['crop']} crop, cap "
                   f"{result['max_depth']:g} m, {scaling}; d_k: fraction with max(gt/pred, pred/gt) < 1.25^k")
        table = _table("Table I: depth", _DEPTH_COLUMNS, result["rows"], PAPER_DEPTH)
    elif task == "normal":
        caption = (f"KITTI stereo 2015, {result['n_images']} images ({result['n_dropped']} in the training split "
                   f"dropped), {result['n_pixels']} LiDAR pixels in the {result['crop']} crop, "
                   f"averaged over {result['average']}; angular errors in degrees, fractions below 11.25/22.5/30")
        table = _table("Table II: surface normals", _NORMAL_COLUMNS, result["rows"], PAPER_NORMALS, _NORMAL_ROWS)
    elif task == "pose":
        caption = (f"KITTI odometry; ATE on {result['snippet_length']}-frame snippets (SfMLearner); "
                   "t_err / r_err: KITTI devkit, 100-800 m segments")
        table = _table("Visual odometry", _POSE_COLUMNS, {f"seq {k}": v for k, v in result["rows"].items()})
    else:
        raise ValueError(f"unknown task {task!r}")
    table.caption = caption
    if console is None:
        console = Console()
        if not console.is_terminal:  # piped to a file or a log: rich would assume 80 columns and wrap the names
            console = Console(width=120)
    console.print(table)
    return table


def write_metrics(output_dir: str | Path, task: str, result: dict, extra: dict | None = None) -> tuple[Path, Path]:
    """Write ``metrics.json`` (everything) and ``metrics.csv`` (one line per table row) into ``output_dir``."""
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    json_path, csv_path = out / "metrics.json", out / "metrics.csv"
    payload = {"task": task, **(extra or {}), **result}
    json_path.write_text(json.dumps(payload, indent=2, default=_json_default, allow_nan=True) + "\n")
    keys = sorted({k for metrics in result["rows"].values() for k in metrics})
    with csv_path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["task", "row", *keys])
        for name, metrics in result["rows"].items():
            writer.writerow([task, name, *(metrics.get(k, "") for k in keys)])
    return json_path, csv_path


def _json_default(value):
    if hasattr(value, "item"):
        return value.item()
    if hasattr(value, "tolist"):
        return value.tolist()
    return str(value)
