"""Where the Hydra configs live, and composing them from Python (tests, notebooks)."""

from __future__ import annotations

import os
from pathlib import Path

from omegaconf import DictConfig

# conf/ sits beside the package in a checkout (pip install -e .); SELFSUP_GEO_CONF points elsewhere.
CONFIG_DIR = Path(os.environ.get("SELFSUP_GEO_CONF", Path(__file__).resolve().parents[1] / "conf"))


def compose(overrides: list[str] | None = None, config_name: str = "train") -> DictConfig:
    """Compose ``conf/<config_name>.yaml`` with command-line style overrides, outside a Hydra app.

    ``hydra.runtime.output_dir`` is not set outside an app, so pass ``paths.output_dir=...`` when training.
    """
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    with initialize_config_dir(version_base="1.3", config_dir=str(CONFIG_DIR), job_name="selfsup_geo"):
        return hydra_compose(config_name=config_name, overrides=overrides or [])
