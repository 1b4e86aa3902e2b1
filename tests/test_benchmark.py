"""The ablation command: every run differs only in loss and seed; results are tabulated and cached."""

import json

from omegaconf import OmegaConf

from selfsup_geo.benchmark import QUICK, RESEARCH, Budget, format_tables, main, run_overrides


def test_runs_differ_only_in_loss_and_seed(tmp_path):
    a = run_overrides("baseline", 0, QUICK, tmp_path / "a", ["data.num_workers=0"])
    b = run_overrides("full", 1, QUICK, tmp_path / "b", ["data.num_workers=0"])
    differing = {x.split("=")[0] for x in set(a) ^ set(b)}
    assert differing == {"loss", "seed", "paths.output_dir"}
    assert "ckpt_path=last" in a  # an interrupted run continues from its last.ckpt
    assert "test=false" in a and f"trainer.max_steps={QUICK.steps}" in a


def test_tables_report_mean_spread_and_paired_differences():
    def run(abs_rel, net=None):
        r = {"abs_rel": abs_rel, "sq_rel": 1.0, "rmse": 5.0, "rmse_log": 0.2, "a1": 0.8, "a2": 0.9, "a3": 0.95,
             "normals_from_depth_mean": 30.0, "normals_from_depth_median": 20.0, "normals_from_depth_a11": 0.3,
             "normals_from_depth_a22": 0.5, "normals_from_depth_a30": 0.6}
        if net is not None:
            r.update({f"normals_net_{k}": v for k, v in
                      {"mean": net, "median": 15.0, "a11": 0.4, "a22": 0.6, "a30": 0.7}.items()})
        return r

    results = {"baseline": {0: run(0.20), 1: run(0.22)}, "full": {0: run(0.18, 25.0), 1: run(0.21, 28.0)}}
    text = format_tables(results)
    assert "| Stereo + Inv.Depth.Smoothness | 0.210 ± 0.014 |" in text
    assert "| Stereo + Normal + Temporal | -0.015 ± 0.007 |" in text  # paired: -0.02 and -0.01
    assert "| 2/2 |" in text  # full wins on abs_rel for both seeds; NormalNet beats depth normals in both runs
    assert "NormalNet | 26.50 ± 2.12" in text

    with_distance = {k: {s: dict(r, near_normals_from_depth_mean=20.0, far_normals_from_depth_mean=60.0,
                                 near_abs_rel=0.1, far_abs_rel=0.3, near_fraction=0.6, far_fraction=0.4)
                         for s, r in runs.items()} for k, runs in results.items()}
    distance = format_tables(with_distance)
    assert "**Normals by true distance**" in distance and "| Stereo + Normal + Temporal | depth | 20.00 ± 0.00 |" \
        in distance and "**abs_rel by true distance**" in distance
    assert "Normals by true distance" not in text  # runs scored before the distance regions: no empty table

    one_seed = format_tables({"baseline": {0: run(0.20)}, "full": {0: run(0.18, 25.0)}})
    assert "| Stereo + Normal + Temporal | 0.180 |" in one_seed and "± 0.000" not in one_seed  # no spread of one


def test_tiny_ablation_runs_and_resumes(tmp_path, monkeypatch):
    out = tmp_path / "ablation"
    args = ["ablation", "--steps", "1", "--size", "32x96", "--num-test", "2", "--seeds", "0",
            "--losses", "baseline", "stereo_normal", "--out", str(out), "--",
            "data.num_workers=0", "data.num_train=2", "data.num_val=2", "data.batch_size=2", "logger=none"]
    assert main(args) == 0
    saved = json.loads((out / "results.json").read_text())
    assert set(saved["results"]) == {"baseline", "stereo_normal"}
    assert "normals_net_mean" in saved["results"]["stereo_normal"]["0"]
    assert "normals_net_mean" not in saved["results"]["baseline"]["0"]
    assert saved["results"]["baseline"]["0"]["images"] == 2  # what the means are over
    tables = (out / "tables.md").read_text()
    assert "Table I" in tables and (out / "results.csv").exists()
    assert "abs_rel by region" in tables and "low_texture_tilted_abs_rel" in saved["results"]["baseline"]["0"]
    assert (out / "curves.png").stat().st_size > 0  # every run's validation curve
    assert len((out / "baseline" / "seed_0" / "per_image.csv").read_text().splitlines()) == 3  # header, 2 images
    assert "| stereo_normal | 0 | 2 |" in (out / "paired_images.md").read_text()  # paired image by image
    assert "Image-paired differences" in (out / "tables.md").read_text()

    import selfsup_geo.train

    def no_training(cfg):
        raise AssertionError("a finished run must not be trained again")

    monkeypatch.setattr(selfsup_geo.train, "train", no_training)
    assert main(args) == 0
    assert Budget(1, 32, 96, 4, 2).overrides()[0] == "trainer.max_steps=1"


def test_an_interrupted_ablation_run_continues_from_its_last_checkpoint(tmp_path):
    import torch

    out = tmp_path / "ablation"
    common = ["--size", "32x96", "--num-test", "2", "--seeds", "0", "--losses", "baseline", "--out", str(out), "--",
              "data.num_workers=0", "data.num_train=4", "data.num_val=2", "data.batch_size=2", "logger=none"]
    assert main(["ablation", "--steps", "1", *common]) == 0
    run = out / "baseline" / "seed_0"
    assert json.loads((run / "test_metrics.json").read_text())["resumed_from_step"] == 0
    # Interrupted at step 1 of 2: the checkpoint is there, the run's result is not. A marker in the checkpoint's
    # learning-curve history shows whether the second invocation continued from it or started afresh.
    (run / "test_metrics.json").unlink()
    ckpt = torch.load(run / "checkpoints" / "last.ckpt", weights_only=False)
    (key,) = [k for k in ckpt["callbacks"] if k.startswith("LearningCurves")]
    history = ckpt["callbacks"][key]["history"]
    history.insert(0, dict(history[0], step=-7.0))
    torch.save(ckpt, run / "checkpoints" / "last.ckpt")
    assert main(["ablation", "--steps", "2", *common]) == 0
    assert json.loads((run / "test_metrics.json").read_text())["resumed_from_step"] == 1
    assert torch.load(run / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 2
    assert (run / "learning_curves.csv").read_text().splitlines()[1].startswith("-7.0,")


def test_the_research_preset_is_the_experiment_config_with_two_lr_drops():
    overrides = RESEARCH.overrides()
    assert overrides[0] == "experiment=research_cpu"
    assert "model.scheduler.milestones=[1800,2550]" in overrides and "trainer.val_check_interval=250" in overrides
    from selfsup_geo.config import compose

    cfg = compose(["paths.output_dir=/tmp/r", *overrides])
    assert (cfg.data.height, cfg.data.width, cfg.trainer.max_steps) == (64, 208, 3000)
    assert list(cfg.model.scheduler.milestones) == [1800, 2550]


def test_the_long_research_preset_doubles_the_schedule_and_keeps_the_rest():
    """``--preset research_long`` and ``experiment=research_cpu_long`` give the same run: 6000 steps, the lr drops
    at the same fractions, everything else the research preset's."""
    from selfsup_geo.benchmark import PRESETS, RESEARCH_LONG
    from selfsup_geo.config import compose

    assert PRESETS["research_long"] is RESEARCH_LONG
    overrides = RESEARCH_LONG.overrides()
    assert overrides[0] == "experiment=research_cpu_long" and "model.scheduler.milestones=[3600,5100]" in overrides
    by_preset = compose(["paths.output_dir=/tmp/r", *overrides])
    by_experiment = compose(["paths.output_dir=/tmp/r", "experiment=research_cpu_long"])
    short = compose(["paths.output_dir=/tmp/r", *RESEARCH.overrides()])
    for cfg in (by_preset, by_experiment):
        assert cfg.trainer.max_steps == 6000 and list(cfg.model.scheduler.milestones) == [3600, 5100]
        for key in ("data", "model.depth_net", "model.normal_net", "model.optimizer"):
            assert OmegaConf.select(cfg, key) == OmegaConf.select(short, key), key
        assert cfg.trainer.val_check_interval == short.trainer.val_check_interval == 250
    # its full-model row, one config away: the fronto-parallel alternative with L_DN at 1
    ldn1 = compose(["loss=tuned_full_research_fronto_alternative_ldn1"]).loss
    assert ldn1 == compose(["loss=tuned_full_research_fronto_alternative", "loss.terms.depth_normal.weight=1"]).loss
    assert ldn1.terms.depth_normal.weight == 1.0 and list(ldn1.terms.depth_normal.plane_alternatives) == ["fronto_parallel"]


def test_labels_name_the_prior_a_config_uses():
    from selfsup_geo.benchmark.tables import label

    assert label("tuned_baseline_research") == "Stereo + Inv.Depth.Smoothness, tuned (tuned_baseline_research)"
    curvature = label("tuned_baseline_research_curvature")  # the smoothness is replaced, so not named
    assert "Curvature" in curvature and "Smoothness" not in curvature
    assert label("tuned_full_research_curvature").startswith("Stereo + Normal + Temporal + Inv.Depth.Curvature")
    assert label("searched_full_research") == "Stereo + Normal + Temporal, searched (searched_full_research)"
    assert label("my_own_loss") == "my_own_loss"


def test_tabulate_merges_run_directories_and_per_run_csvs(tmp_path):
    def metrics(abs_rel):
        return {"abs_rel": abs_rel, "sq_rel": 1.0, "rmse": 5.0, "rmse_log": 0.2, "a1": 0.8, "a2": 0.9, "a3": 0.95,
                "normals_from_depth_mean": 50.0, "normals_from_depth_median": 45.0, "normals_from_depth_a11": 0.1,
                "normals_from_depth_a22": 0.2, "normals_from_depth_a30": 0.3}

    loss_dir = tmp_path / "later" / "tuned_full_research"
    for seed, value in ((0, 0.18), (1, 0.19)):
        (loss_dir / f"seed_{seed}").mkdir(parents=True)
        (loss_dir / f"seed_{seed}" / "test_metrics.json").write_text(json.dumps(metrics(value)))
    csv_file = tmp_path / "earlier.csv"
    csv_file.write_text("loss,seed,abs_rel,rmse\nbaseline,0,0.20,6.0\nbaseline,1,0.21,6.5\nother,0,0.5,9.0\n")
    out = tmp_path / "merged"
    assert main(["tabulate", "--out", str(out), "--reference", "base", "--csv", f"base={csv_file}:baseline",
                 "--run", f"variant={loss_dir}"]) == 0
    tables = (out / "tables.md").read_text()
    # paired against the CSV's baseline: -0.02 in both seeds, rmse -1.0 and -1.5 m, a win in both
    assert "| variant | -0.020 ± 0.000 | -1.250 ± 0.354 | n/a | 2/2 |" in tables
    rows = (out / "results.csv").read_text().splitlines()
    assert rows[0].startswith("loss,seed") and len(rows) == 5 and not any(r.startswith("other") for r in rows)
    assert (out / "variant" / "seed_0" / "test_metrics.json").exists()  # linked, for the curves

    # One row from two sources: seed 0 from the CSV, seed 1 from a run directory of another ablation.
    other = tmp_path / "other" / "baseline" / "seed_1"
    other.mkdir(parents=True)
    (other / "test_metrics.json").write_text(json.dumps(metrics(0.25)))
    csv_file.write_text("loss,seed,abs_rel,rmse\nbaseline,0,0.20,6.0\n")
    assert main(["tabulate", "--out", str(out), "--csv", f"base={csv_file}:baseline", "--run", f"base={other.parent}",
                 "--run", f"variant={loss_dir}"]) == 0
    tables = (out / "tables.md").read_text()
    assert "| base | 0.225 ± 0.035 |" in tables and (out / "base" / "seed_1" / "test_metrics.json").exists()


def test_tabulate_names_what_is_missing(tmp_path, capsys):
    import pytest

    with pytest.raises(SystemExit):
        main(["tabulate", "--out", str(tmp_path / "o"), "--run", f"x={tmp_path / 'nothing'}"])
    assert "no seed_<k>/test_metrics.json under" in capsys.readouterr().err


def test_tabulate_warns_when_rows_were_scored_on_different_test_images(tmp_path, capsys):
    metrics = {"abs_rel": 0.2, "sq_rel": 1.0, "rmse": 5.0, "rmse_log": 0.2, "a1": 0.8, "a2": 0.9, "a3": 0.95}
    short = tmp_path / "a" / "baseline" / "seed_0"  # an older run: scored on its config's 200 test images
    short.mkdir(parents=True)
    (short / "test_metrics.json").write_text(json.dumps(metrics))
    (short / "config_resolved.yaml").write_text("data:\n  num_test: 200\n")
    long = tmp_path / "b" / "full" / "seed_0"  # scored on 1000 (its per_image.csv says)
    long.mkdir(parents=True)
    (long / "test_metrics.json").write_text(json.dumps(dict(metrics, abs_rel=0.18)))
    (long / "per_image.csv").write_text("image,abs_rel\n" + "".join(f"{i},0.18\n" for i in range(1000)))
    # A rescored run's CSV row has text columns (split, checkpoint): they are not metrics.
    rescored = tmp_path / "rescored.csv"
    rescored.write_text("loss,seed,abs_rel,images,split,checkpoint\nfull,1,0.19,1000,test,/x/last.ckpt\n")
    out = tmp_path / "merged"
    assert main(["tabulate", "--out", str(out), "--run", f"base={short.parent}", "--run", f"full={long.parent}",
                 "--csv", f"full={rescored}:full"]) == 0
    tables = (out / "tables.md").read_text()
    assert "scored on different numbers of test images" in tables
    assert "base: 200 (seeds 0)" in tables and "full: 1000 (seeds 0, 1)" in tables
    assert "different numbers of test images" in capsys.readouterr().err

    (short / "config_resolved.yaml").write_text("data:\n  num_test: 1000\n")
    assert main(["tabulate", "--out", str(out), "--run", f"base={short.parent}", "--run", f"full={long.parent}"]) == 0
    assert "different numbers of test images" not in (out / "tables.md").read_text()
