"""Learning curves: every validation's metrics against the step, as a CSV and a PNG in the run directory.

A reader should see a plateau, not be told about one: ``LearningCurves`` appends ``val/abs_rel``, NormalNet's and
the from-depth normals' mean errors (and any other tracked metric) at each validation, rewrites
``learning_curves.csv`` and ``learning_curves.png``, and at the end of training writes ``plateau.json`` with the
relative improvement of the first metric over the last quarter of training (:func:`last_quarter_improvement`).
The history travels in checkpoints, so a resumed run continues its curve.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import lightning as L

__all__ = ["DEFAULT_CURVES", "LearningCurves", "last_quarter_improvement", "plot_curves", "plot_seed_bands",
           "read_curves"]

# metric -> (panel, label); metrics sharing a panel are drawn together.
DEFAULT_CURVES = {
    "val/abs_rel": ("depth abs_rel", "abs_rel"),
    "val/normals_net_mean": ("normal mean error (deg)", "NormalNet"),
    "val/normals_from_depth_mean": ("normal mean error (deg)", "from depth"),
}


def last_quarter_improvement(steps: Sequence[float], values: Sequence[float]) -> float:
    """Relative improvement ``(v(0.75 T) - v(T)) / v(0.75 T)`` over the last quarter of a curve.

    ``T`` is the last step; ``v(0.75 T)`` is the value at the last validation at or before ``0.75 T`` (the
    earliest one if none is), so a curve validated every ``k`` steps is compared over at least a quarter. Positive
    means still improving; the research preset counts a run as converged below 0.03. NaN with fewer than 2 points.
    """
    points = [(s, v) for s, v in zip(steps, values) if v is not None and math.isfinite(v)]
    if len(points) < 2:
        return math.nan
    last_step, last = points[-1]
    before = [v for s, v in points[:-1] if s <= 0.75 * last_step]
    start = before[-1] if before else points[0][1]
    return (start - last) / start if start else math.nan


def read_curves(path: str | Path) -> dict[str, list[float]]:
    """A ``learning_curves.csv`` as columns (``step`` and each metric; missing cells are NaN)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    columns = rows[0].keys() if rows else []
    return {k: [float(r[k]) if r[k] not in ("", None) else math.nan for r in rows] for k in columns}


def _panels(curves: Mapping[str, tuple[str, str]], panel_size: tuple[float, float]):
    """A figure with one panel per metric group of ``curves``: (pyplot, figure, axes row, panel names)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = list(dict.fromkeys(panel for panel, _ in curves.values()))
    fig, axes = plt.subplots(1, len(panels), figsize=(panel_size[0] * len(panels), panel_size[1]), squeeze=False)
    return plt, fig, axes[0], panels


def _save(plt, fig, axes, panels: list[str], path: str | Path, title: str | None, legend_size: int) -> Path:
    """Label the panels, add the legends and the title, write the PNG and close the figure."""
    for ax, panel in zip(axes, panels):
        ax.set_xlabel("optimiser step")
        ax.set_ylabel(panel)
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=legend_size)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


_STYLES = ["-", "--", ":", "-."]


def plot_curves(runs: Mapping[str, Mapping[str, Sequence[float]]], path: str | Path,
                curves: Mapping[str, tuple[str, str]] = DEFAULT_CURVES, title: str | None = None) -> Path:
    """Draw curves of one or several runs (``{run label: columns}``, columns as :func:`read_curves` gives) into a
    PNG with one panel per metric group, the step on the x axis."""
    plt, fig, axes, panels = _panels(curves, (5.2, 3.6))
    for i, (run, columns) in enumerate(runs.items()):
        for j, (metric, (panel, label)) in enumerate(curves.items()):
            values = columns.get(metric)
            if values is None or all(not math.isfinite(v) for v in values):
                continue
            name = f"{run}: {label}" if len(runs) > 1 else label
            axes[panels.index(panel)].plot(columns["step"], values, _STYLES[j % len(_STYLES)], color=f"C{i}",
                                           marker=".", label=name)
    return _save(plt, fig, axes, panels, path, title, legend_size=7)


def plot_seed_bands(groups: Mapping[str, Sequence[Mapping[str, Sequence[float]]]], path: str | Path,
                    curves: Mapping[str, tuple[str, str]] = DEFAULT_CURVES, title: str | None = None) -> Path:
    """Like :func:`plot_curves` for groups of runs (``{group label: [columns of each seed]}``): per group and
    metric, the mean over its runs at each step as a line and their range as a band, so that a dozen runs of a
    few methods stay readable. Steps missing from a run are left out of that step's mean."""
    plt, fig, axes, panels = _panels(curves, (5.6, 4.0))
    for i, (group, runs) in enumerate(groups.items()):
        for j, (metric, (panel, label)) in enumerate(curves.items()):
            by_step: dict[float, list[float]] = {}
            for columns in runs:
                for step, value in zip(columns.get("step", []), columns.get(metric, [])):
                    if math.isfinite(value):
                        by_step.setdefault(step, []).append(value)
            if not by_step:
                continue
            steps = sorted(by_step)
            ax = axes[panels.index(panel)]
            mean = [sum(by_step[s]) / len(by_step[s]) for s in steps]
            ax.plot(steps, mean, _STYLES[j % len(_STYLES)], color=f"C{i}", marker=".",
                    label=f"{group} (n={len(runs)}): {label}")
            if len(runs) > 1:
                ax.fill_between(steps, [min(by_step[s]) for s in steps], [max(by_step[s]) for s in steps],
                                color=f"C{i}", alpha=0.15, linewidth=0)
    return _save(plt, fig, axes, panels, path, title, legend_size=6)


class LearningCurves(L.Callback):
    """Record the tracked validation metrics at every validation; write the CSV, the PNG and ``plateau.json``.

    Args:
        dirpath: where the files go (default: the trainer's ``default_root_dir``, the run directory).
        metrics: metric names to track (default: :data:`DEFAULT_CURVES`); the first decides the plateau.
    """

    def __init__(self, dirpath: str | None = None, metrics: Sequence[str] | None = None):
        self.dirpath = dirpath
        self.metrics = list(metrics) if metrics else list(DEFAULT_CURVES)
        self.history: list[dict[str, float]] = []

    def _dir(self, trainer: L.Trainer) -> Path:
        return Path(self.dirpath or trainer.default_root_dir)

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking or not trainer.is_global_zero:
            return
        logged = trainer.callback_metrics
        row = {"step": float(trainer.global_step)}
        row.update({m: float(logged[m]) if m in logged else math.nan for m in self.metrics})
        self.history = [r for r in self.history if r["step"] != row["step"]] + [row]
        self.write(trainer)

    def on_fit_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not trainer.is_global_zero or not self.history:
            return
        self.write(trainer)
        first = self.metrics[0]
        improvement = last_quarter_improvement([r["step"] for r in self.history], [r[first] for r in self.history])
        summary = {"metric": first, "last_quarter_improvement": improvement,
                   "converged_below_3_percent": bool(improvement < 0.03) if math.isfinite(improvement) else None,
                   "final": self.history[-1][first], "steps": self.history[-1]["step"]}
        (self._dir(trainer) / "plateau.json").write_text(json.dumps(summary, indent=2))

    def write(self, trainer: L.Trainer) -> None:
        out = self._dir(trainer)
        out.mkdir(parents=True, exist_ok=True)
        with open(out / "learning_curves.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=["step", *self.metrics])
            writer.writeheader()
            writer.writerows(self.history)
        columns = {k: [r[k] for r in self.history] for k in ["step", *self.metrics]}
        curves = {m: DEFAULT_CURVES.get(m, (m, m)) for m in self.metrics}
        plot_curves({out.name: columns}, out / "learning_curves.png", curves, title=str(out))

    def state_dict(self) -> dict:
        return {"history": self.history}

    def load_state_dict(self, state_dict: dict) -> None:
        self.history = list(state_dict.get("history", []))
