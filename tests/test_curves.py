"""Learning curves: the plateau measure, and the callback's files in a real (tiny) training run."""

import json
import math

import pytest

from selfsup_geo.lightning.curves import LearningCurves, last_quarter_improvement, read_curves


def test_last_quarter_improvement_compares_the_value_at_three_quarters_with_the_last():
    steps = [250, 500, 750, 1000]
    assert last_quarter_improvement(steps, [1.0, 0.5, 0.40, 0.38]) == pytest.approx(0.05)  # 0.40 -> 0.38
    assert last_quarter_improvement(steps, [1.0, 0.5, 0.40, 0.42]) == pytest.approx(-0.05)  # got worse
    # validations every 300 steps: the last at or before 0.75 * 1200 = 900 is the start
    assert last_quarter_improvement([300, 600, 900, 1200], [0.9, 0.5, 0.4, 0.3]) == pytest.approx(0.25)
    assert math.isnan(last_quarter_improvement([100], [0.5]))
    assert last_quarter_improvement([100, 200], [float("nan"), 0.5]) != last_quarter_improvement([100, 200], [0.6, 0.5])


def test_the_callback_writes_curves_and_plateau_and_keeps_its_history_in_checkpoints(tiny_overrides, tmp_path):
    from selfsup_geo.config import compose
    from selfsup_geo.train import train

    cfg = compose([*tiny_overrides, "loss=full", "trainer.max_steps=4", "trainer.val_check_interval=2",
                   "validate_untrained=false", "test=false", "callbacks.visualization=null", "data.num_train=8"])
    train(cfg)
    curves = read_curves(tmp_path / "learning_curves.csv")
    assert curves["step"] == [2.0, 4.0]
    assert all(math.isfinite(v) for k in ("val/abs_rel", "val/normals_net_mean", "val/normals_from_depth_mean")
               for v in curves[k])
    assert (tmp_path / "learning_curves.png").stat().st_size > 1000
    plateau = json.loads((tmp_path / "plateau.json").read_text())
    assert plateau["steps"] == 4 and plateau["metric"] == "val/abs_rel"
    assert plateau["last_quarter_improvement"] == pytest.approx(
        (curves["val/abs_rel"][0] - curves["val/abs_rel"][1]) / curves["val/abs_rel"][0])

    import torch

    state = torch.load(tmp_path / "checkpoints" / "last.ckpt", weights_only=False)["callbacks"]
    (history,) = [v["history"] for k, v in state.items() if k.startswith("LearningCurves")]
    restored = LearningCurves()
    restored.load_state_dict({"history": history})
    assert [r["step"] for r in restored.history] == [2.0, 4.0]


def test_ablation_curves_draw_one_band_per_loss_when_there_are_several_seeds(tmp_path, monkeypatch):
    from selfsup_geo.benchmark import tables

    def write(loss, seed, rows):
        run = tmp_path / loss / f"seed_{seed}"
        run.mkdir(parents=True)
        lines = ["step,val/abs_rel,val/normals_net_mean,val/normals_from_depth_mean"]
        lines += [f"{s},{a},,{n}" for s, a, n in rows]
        (run / "learning_curves.csv").write_text("\n".join(lines) + "\n")

    write("baseline", 0, [(250, 0.30, 60.0), (500, 0.26, 58.0)])
    write("baseline", 1, [(250, 0.32, 61.0)])  # stopped early: step 500 averages the runs that have it
    write("full", 0, [(250, 0.29, 55.0), (500, 0.25, 53.0)])
    write("full", 1, [(250, 0.31, 57.0), (500, 0.27, 55.0)])
    drawn = {}
    monkeypatch.setattr(tables, "plot_seed_bands", lambda groups, path, **kw: drawn.update(groups) or path)
    results = {"baseline": {0: {}, 1: {}}, "full": {0: {}, 1: {}}}
    assert tables.plot_ablation_curves(tmp_path, results) == tmp_path / "curves.png"
    assert [len(runs) for runs in drawn.values()] == [2, 2]
    assert drawn["baseline"][1]["val/abs_rel"] == [0.32]

    from selfsup_geo.lightning.curves import plot_seed_bands

    png = plot_seed_bands(drawn, tmp_path / "bands.png")
    assert png.stat().st_size > 0
