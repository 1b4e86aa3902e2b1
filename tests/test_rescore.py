"""``benchmark rescore``: finished runs scored again on more images or the other split, paired image by image."""

import csv
import json
import math

import pytest
import torch

from selfsup_geo.benchmark import main
from selfsup_geo.benchmark.rescore import image_paired_differences, load_for_scoring


@pytest.fixture(scope="module")
def tiny_ablation(tmp_path_factory):
    out = tmp_path_factory.mktemp("ablation")
    args = ["ablation", "--steps", "1", "--size", "32x96", "--num-test", "2", "--seeds", "0", "--losses",
            "baseline", "stereo_normal", "--out", str(out), "--", "data.num_workers=0", "data.num_train=2",
            "data.num_val=2", "data.batch_size=2", "logger=none", "data.cache_dir=null"]
    assert main(args) == 0
    return out


def _per_image(path):
    with open(path, newline="") as f:
        return [float(r["abs_rel"]) for r in csv.DictReader(f)]


def test_rescore_reproduces_the_ablation_and_extends_it(tiny_ablation, tmp_path):
    runs = ["--run", f"base={tiny_ablation / 'baseline'}", "--run", f"sn={tiny_ablation / 'stereo_normal'}"]
    assert main(["rescore", "--out", str(tmp_path / "same"), "--num", "2", *runs]) == 0
    for name, loss in (("base", "baseline"), ("sn", "stereo_normal")):
        ablation = json.loads((tiny_ablation / loss / "seed_0" / "test_metrics.json").read_text())
        again = json.loads((tmp_path / "same" / name / "seed_0" / "test_metrics.json").read_text())
        assert again["abs_rel"] == pytest.approx(ablation["abs_rel"], rel=1e-12)
        assert again["images"] == 2 and again["split"] == "test"
    assert main(["rescore", "--out", str(tmp_path / "more"), "--num", "3", *runs]) == 0
    two = _per_image(tmp_path / "same" / "base" / "seed_0" / "per_image.csv")
    three = _per_image(tmp_path / "more" / "base" / "seed_0" / "per_image.csv")
    assert len(three) == 3 and three[:2] == pytest.approx(two, rel=1e-12)  # the larger split holds the smaller
    paired = (tmp_path / "more" / "paired_images.md").read_text()
    assert "| sn | 0 | 3 |" in paired
    assert (tmp_path / "more" / "paired_images.png").stat().st_size > 0
    with open(tmp_path / "more" / "per_image.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert [(r["row"], r["image"]) for r in table] == [("base", "0"), ("base", "1"), ("base", "2"), ("sn", "0"),
                                                        ("sn", "1"), ("sn", "2")]
    assert "Table I" in (tmp_path / "more" / "tables.md").read_text()


def test_rescore_scores_the_val_split_and_does_not_score_twice(tiny_ablation, tmp_path, monkeypatch):
    args = ["rescore", "--out", str(tmp_path), "--split", "val", "--num", "2",
            "--run", f"base={tiny_ablation / 'baseline'}"]
    assert main(args) == 0
    val = json.loads((tmp_path / "base" / "seed_0" / "test_metrics.json").read_text())
    test = json.loads((tiny_ablation / "baseline" / "seed_0" / "test_metrics.json").read_text())
    assert val["split"] == "val" and val["abs_rel"] != test["abs_rel"]  # other scenes

    import selfsup_geo.benchmark.rescore as rescore_module

    def no_scoring(*a, **k):
        raise AssertionError("a scored run must not be scored again")

    monkeypatch.setattr(rescore_module, "load_for_scoring", no_scoring)
    assert main(args) == 0


def test_a_checkpoint_whose_loss_no_longer_builds_is_still_scored(tiny_ablation, tmp_path, capsys):
    source = tiny_ablation / "stereo_normal" / "seed_0" / "checkpoints" / "last.ckpt"
    checkpoint = torch.load(source, map_location="cpu", weights_only=False)
    checkpoint["selfsup_geo_config"]["loss"]["terms"]["depth_normal"]["renamed_since"] = True
    old = tmp_path / "old.ckpt"
    torch.save(checkpoint, old)
    module, cfg = load_for_scoring(old)
    assert "unknown option(s) ['renamed_since']" in capsys.readouterr().out
    assert cfg.data.height == 32 and module.normal_net is not None
    reference, _ = load_for_scoring(source)
    for a, b in zip(module.state_dict().values(), reference.state_dict().values()):
        assert torch.equal(a, b)


def test_image_paired_differences():
    d = image_paired_differences([0.1, 0.2, 0.3, math.nan], [0.2, 0.2, 0.5, 0.1])
    assert d["n"] == 3 and d["mean"] == pytest.approx(-0.1)
    assert d["se"] == pytest.approx(0.1 / math.sqrt(3))  # differences -0.1, 0, -0.2: sample std 0.1
    assert d["better"] == pytest.approx(2 / 3) and d["relative"] == pytest.approx(-0.1 / 0.3)
    assert d["median_relative"] == pytest.approx(-0.4)  # relative changes -0.5, 0, -0.4
    with pytest.raises(ValueError, match="at least two images"):
        image_paired_differences([0.1], [0.2])


def test_rescore_names_what_is_missing(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["rescore", "--out", str(tmp_path), "--num", "4", "--run", f"x={tmp_path / 'nowhere'}"])
    assert "no seed_<k>/checkpoints/last.ckpt" in capsys.readouterr().err


def test_a_run_still_training_is_not_scored(tiny_ablation, tmp_path, capsys):
    loss_dir = tmp_path / "runs"
    checkpoint = torch.load(tiny_ablation / "baseline" / "seed_0" / "checkpoints" / "last.ckpt", map_location="cpu",
                            weights_only=False)
    checkpoint["selfsup_geo_config"]["trainer"]["max_steps"] = 3000  # a periodic last.ckpt at step 1 of 3000
    (loss_dir / "seed_0" / "checkpoints").mkdir(parents=True)
    torch.save(checkpoint, loss_dir / "seed_0" / "checkpoints" / "last.ckpt")
    with pytest.raises(SystemExit):
        main(["rescore", "--out", str(tmp_path / "out"), "--num", "2", "--run", f"x={loss_dir}"])
    assert "at step 1 of 3000" in capsys.readouterr().out
    assert main(["rescore", "--out", str(tmp_path / "out"), "--num", "2", "--run", f"x={loss_dir}",
                 "--allow-unfinished"]) == 0


def test_worst_images_lists_where_a_row_loses_most(tiny_ablation, tmp_path, monkeypatch, capsys):
    import runpy
    import sys
    from pathlib import Path

    out = tmp_path / "rescored"
    assert main(["rescore", "--out", str(out), "--num", "3", "--run", f"base={tiny_ablation / 'baseline'}",
                 "--run", f"sn={tiny_ablation / 'stereo_normal'}"]) == 0
    capsys.readouterr()
    script = Path(__file__).resolve().parents[1] / "benchmarks" / "worst_images.py"
    monkeypatch.setattr(sys, "argv", ["worst_images.py", str(out), "--reference", "base", "--row", "sn",
                                      "--count", "2", "--plot", str(tmp_path / "worst.png")])
    runpy.run_path(str(script), run_name="__main__")
    text = capsys.readouterr().out
    base, sn = (_per_image(out / n / "seed_0" / "per_image.csv") for n in ("base", "sn"))
    first = max(range(3), key=lambda i: sn[i] - base[i])
    assert f"image {first}: Δ abs_rel {sn[first] - base[first]:+.3f}" in text  # the largest loss first
    assert text.count("of pixels > 2x too far") == 4 and (tmp_path / "worst.png").stat().st_size > 0
