"""Reproducible experiments on the synthetic world: ``python -m selfsup_geo.benchmark ablation [options]``.

``ablation`` trains loss configurations alike and reports the paper's Tables I and II (see :mod:`.ablation`);
:mod:`.tables` writes the report.
"""

from .ablation import (
    LOSSES,
    PRESETS,
    QUICK,
    RESEARCH,
    RESEARCH_LONG,
    STANDARD,
    Budget,
    ablation,
    main,
    run_overrides,
)
from .tables import LOSS_LABELS, format_tables, write_results

__all__ = ["LOSSES", "LOSS_LABELS", "PRESETS", "QUICK", "RESEARCH", "RESEARCH_LONG", "STANDARD", "Budget", "ablation",
           "format_tables", "main", "run_overrides", "write_results"]
