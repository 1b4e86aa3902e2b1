"""The paper's weight search as a command: the best weights of an Optuna sweep written as a loss config.

The paper found its weights "via grid search". ``conf/hparams_search/*.yaml`` run Hydra's Optuna sweeper over the
prior weights of a loss config, each trial a training run scored on the validation split (``optimized_metric``,
the final ``val/abs_rel``); at the end :class:`TunedLossConfig` writes the best trial's weights as a loss config
that trains as it is::

    python -m selfsup_geo.train hparams_search=full_weights            # needs `pip install -e ".[sweep]"`
    python -m selfsup_geo.train -cd <sweep dir>/configs loss=tuned_full   # train with the best weights

(``-cd`` adds the folder to Hydra's config search path; copy the YAML file into ``conf/loss/`` to keep it.)
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

log = logging.getLogger(__name__)

__all__ = ["TunedLossConfig", "tuned_loss_config"]


def tuned_loss_config(loss: DictConfig, best_params: dict[str, Any]) -> DictConfig:
    """``loss`` (a composed ``cfg.loss``) with the sweep's ``loss.*`` parameters set to the best trial's values.

    Raises:
        KeyError: a best parameter that is not a ``loss.`` key, or names no existing key of ``loss``.
    """
    tuned = OmegaConf.create(OmegaConf.to_container(loss, resolve=True))
    for key, value in best_params.items():
        if not key.startswith("loss."):
            raise KeyError(f"searched parameter {key!r} is not a loss key (loss.terms.<term>.<option>); a tuned "
                           "loss config can only hold loss keys")
        path = key.removeprefix("loss.")
        if OmegaConf.select(tuned, path, default=None) is None:
            raise KeyError(f"searched parameter {key!r} names no key of the loss config (terms are: "
                           f"{', '.join(tuned.get('terms', {}))})")
        OmegaConf.update(tuned, path, value, merge=False)
    return tuned


class TunedLossConfig(Callback):
    """Hydra callback: after an Optuna multirun, write ``<sweep dir>/configs/loss/<name>.yaml``.

    Args:
        name: the config's name, i.e. what ``loss=<name>`` selects.
    """

    def __init__(self, name: str = "tuned"):
        self.name = name

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(config.hydra.sweep.dir)
        results_file = sweep_dir / "optimization_results.yaml"
        if not results_file.exists():
            log.warning("no %s: the sweeper is not Optuna, or no trial finished; no tuned loss config written",
                        results_file)
            return
        results = OmegaConf.load(results_file)
        best_value = float(results.get("best_value", math.nan))
        best_params = dict(results.get("best_params") or {})
        tuned = tuned_loss_config(config.loss, best_params)
        out = sweep_dir / "configs" / "loss" / f"{self.name}.yaml"
        out.parent.mkdir(parents=True, exist_ok=True)
        header = (f"# Written by selfsup_geo.hparams_search.TunedLossConfig from {results_file}\n"
                  f"# best {config.get('optimized_metric')} = {best_value:.6g} (validation split) with\n"
                  + "".join(f"#   {k} = {v}\n" for k, v in best_params.items())
                  + f"# Train with it: python -m selfsup_geo.train -cd {sweep_dir / 'configs'} loss={self.name}\n")
        tmp = out.with_suffix(".yaml.tmp")
        tmp.write_text(header + OmegaConf.to_yaml(tuned))
        tmp.replace(out)
        log.info("tuned loss config: %s (python -m selfsup_geo.train -cd %s loss=%s)", out, out.parent.parent,
                 self.name)
