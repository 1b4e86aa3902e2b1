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
