"""The paper's weight search: an Optuna sweep whose best weights come back as a loss config that trains."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from omegaconf import OmegaConf

from selfsup_geo.hparams_search import tuned_loss_config

REPO = Path(__file__).resolve().parents[1]
TINY = ["debug=fast_dev_run", "data.height=32", "data.width=96", "data.num_val=2", "data.batch_size=2",
        "data.cache_dir=null", "callbacks.visualization=null"]

pytest.importorskip("hydra_plugins.hydra_optuna_sweeper")


def _train(args, cwd):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "selfsup_geo.train", *args], check=False, cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


FULL_KEYS = {"loss.terms.depth_normal.weight", "loss.terms.normal_direction.weight",
             "loss.terms.normal_smoothness.weight", "loss.terms.depth_temporal.weight",
             "loss.terms.normal_temporal.weight", "loss.terms.normal_direction.detach_target"}


def _same(a, b):
    """Equal searched values: bools (the detach switch) exactly, weights to float precision."""
    return a is b if isinstance(b, bool) else a == pytest.approx(b)


@pytest.mark.slow
def test_a_two_trial_sweep_writes_the_best_weights_as_a_loss_config_that_trains(tmp_path):
    search, name, keys = "full_weights", "tuned_full", FULL_KEYS
    result = _train([f"hparams_search={search}", "hydra.sweeper.n_trials=2", "hydra.sweeper.sampler.n_startup_trials=2",
                     f"paths.root_dir={tmp_path}", *TINY], cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    (sweep,) = (tmp_path / "outputs" / "train" / "multiruns").iterdir()
    best = yaml.safe_load((sweep / "optimization_results.yaml").read_text())
    assert set(best["best_params"]) == keys
    trials = sorted(sweep.glob("trial_*"))
    assert len(trials) == 2 and all((t / "metrics.yaml").exists() for t in trials)
    values = [yaml.safe_load((t / "metrics.yaml").read_text())["val/abs_rel"] for t in trials]
    assert best["best_value"] == pytest.approx(min(values))
    tuned_file = sweep / "configs" / "loss" / f"{name}.yaml"
    tuned = OmegaConf.load(tuned_file)
    for key, value in best["best_params"].items():
        assert _same(OmegaConf.select(tuned, key.removeprefix("loss.")), value)
    assert (sweep / "sweep_summary.yaml").exists()

    # The written config is a loss config: `-cd <sweep>/configs loss=<name>` trains with those weights.
    run_dir = tmp_path / "retrain"
    result = _train(["-cd", str(sweep / "configs"), f"loss={name}", f"paths.output_dir={run_dir}",
                     f"hydra.run.dir={run_dir}", *TINY], cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    resolved = OmegaConf.load(run_dir / "config_resolved.yaml")
    for key, value in best["best_params"].items():
        assert _same(OmegaConf.select(resolved, key), value)


@pytest.mark.slow
def test_a_search_in_a_sqlite_study_resumes_with_its_earlier_trials(tmp_path):
    """docs/training.md, "Resuming a search": the same storage and study, a new sweep dir: the study goes on."""
    storage = f"sqlite:///{tmp_path / 'search.db'}"
    common = ["hparams_search=baseline_weights", "hydra.sweeper.n_trials=1", "hydra.sweeper.sampler.n_startup_trials=2",
              f"hydra.sweeper.storage={storage}", f"paths.root_dir={tmp_path}", *TINY]
    values = []
    for part in ("first", "second"):
        result = _train([*common, f"hydra.sweep.dir={tmp_path / part}"], cwd=tmp_path)
        assert result.returncode == 0, result.stderr[-3000:]
        (trial,) = (tmp_path / part).glob("trial_*")
        values.append(yaml.safe_load((trial / "metrics.yaml").read_text())["val/abs_rel"])
    import optuna

    study = optuna.load_study(study_name="baseline_weights", storage=storage)
    assert [t.state.name for t in study.trials] == ["COMPLETE", "COMPLETE"]
    assert sorted(t.value for t in study.trials) == pytest.approx(sorted(values))
    best = yaml.safe_load((tmp_path / "second" / "optimization_results.yaml").read_text())
    assert best["best_value"] == pytest.approx(min(values))  # the best of both parts, not of the second alone


def test_both_searches_get_the_same_budget_and_search_only_their_priors():
    from hydra import compose, initialize_config_dir

    from selfsup_geo.config import CONFIG_DIR

    with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):
        sweeps = {s: compose("train", [f"hparams_search={s}", "paths.output_dir=/tmp/h"], return_hydra_config=True)
                  for s in ("full_weights", "baseline_weights")}
    full, base = (sweeps[s].hydra.sweeper for s in ("full_weights", "baseline_weights"))
    assert set(full.params) == FULL_KEYS and set(base.params) == {"loss.terms.inv_depth_smoothness.weight"}
    assert full.n_trials == base.n_trials and full.sampler == base.sampler
    assert full.params["loss.terms.depth_normal.weight"] == base.params["loss.terms.inv_depth_smoothness.weight"]


def test_tuned_loss_config_sets_the_searched_weights_and_refuses_other_keys():
    loss = OmegaConf.create({"terms": {"photometric": {"weight": 1.0}, "depth_normal": {"weight": 13.0}}})
    tuned = tuned_loss_config(loss, {"loss.terms.depth_normal.weight": 2.5})
    assert tuned.terms.depth_normal.weight == 2.5 and loss.terms.depth_normal.weight == 13.0
    with pytest.raises(KeyError, match="not a loss key"):
        tuned_loss_config(loss, {"model.optimizer.lr": 1e-4})
    with pytest.raises(KeyError, match="terms are: photometric, depth_normal"):
        tuned_loss_config(loss, {"loss.terms.normal_direction.weight": 1.0})

