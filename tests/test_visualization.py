"""Colour maps, normal maps, grids, and the VisualizationCallback in a tiny training (PNG, TensorBoard)."""

import cv2
import numpy as np
import pytest
import torch
from hydra.utils import instantiate

from selfsup_geo.checkpoint import load_module
from selfsup_geo.config import compose
from selfsup_geo.lightning.visualization import VisualizationCallback
from selfsup_geo.train import train
from selfsup_geo.visualize import (
    TITLE_HEIGHT,
    add_depth_colorbar,
    colorize,
    colorize_depth,
    depth_display_range,
    image_to_uint8,
    normals_to_rgb,
    titled_grid,
)


def test_normal_colours_follow_the_documented_mapping():
    # Columns: facing the camera, the road (pointing up = -y), a wall facing right (+x), zeros (sky in GT).
    normals = np.array([[0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0]]).reshape(3, 1, 4)
    rgb = normals_to_rgb(normals)[0]
    np.testing.assert_array_equal(rgb, [[128, 128, 255], [128, 255, 128], [255, 128, 128], [0, 0, 0]])


def test_depth_colours_are_bright_near_dark_far_black_unknown():
    depth = np.array([[1.0, 5.0, 50.0, 0.0]])
    rgb, (lo, hi) = colorize_depth(depth, 1.0, 50.0, cmap="magma")
    brightness = rgb[0].astype(int).sum(axis=1)
    assert brightness[0] > brightness[1] > brightness[2] and brightness[3] == 0
    # Linear in inverse depth: 5 m sits at (1/5 - 1/50) / (1 - 1/50) of the map.
    np.testing.assert_array_equal(rgb[0, 1], colorize(np.array([[(0.2 - 0.02) / 0.98]]), 0.0, 1.0)[0, 0])
    assert (lo, hi) == (1.0, 50.0)
    with pytest.raises(ValueError, match="unknown colour map 'rainbow'; choose one of: magma"):
        colorize(depth, 0.0, 1.0, cmap="rainbow")


def test_colour_bar_runs_from_near_at_the_top_to_far_at_the_bottom():
    rgb, (lo, hi) = colorize_depth(np.full((60, 80), 10.0), 2.0, 40.0)
    with_bar = add_depth_colorbar(rgb, lo, hi)
    assert with_bar.shape[0] == 60 and with_bar.shape[1] > 80
    np.testing.assert_array_equal(with_bar[:, :80], rgb)
    bar = with_bar[:, 84]  # first column of the bar, after a 4-pixel gap
    np.testing.assert_array_equal(bar[0], colorize_depth(np.array([[2.0]]), 2.0, 40.0)[0][0, 0])
    np.testing.assert_array_equal(bar[-1], colorize_depth(np.array([[40.0]]), 2.0, 40.0)[0][0, 0])


def test_titled_grid_wraps_each_row_of_tiles_onto_lines_under_titles():
    H, W = 4, 6
    tiles = [[np.full((H, W, 3), 10 * (5 * r + p), np.uint8) for p in range(5)] for r in range(2)]
    grid = titled_grid(tiles, list("abcde"), columns=3)
    line = TITLE_HEIGHT + H
    assert grid.shape == (2 * 2 * line, 3 * W, 3)  # 2 rows x ceil(5 / 3) lines, 3 columns
    # Tile 4 of row 1: line 1 * 2 + 4 // 3 = 3, column 4 % 3 = 1.
    np.testing.assert_array_equal(grid[3 * line + TITLE_HEIGHT : 4 * line, W : 2 * W], tiles[1][4])
    np.testing.assert_array_equal(grid[3 * line + TITLE_HEIGHT : 4 * line, 2 * W :], 255)  # the empty cell
    assert titled_grid(tiles, list("abcde")).shape == (2 * line, 5 * W, 3)
    with pytest.raises(ValueError, match="tile \\(1, 0\\) 'a' is \\(5, 6, 3\\)"):
        titled_grid([tiles[0], [np.zeros((5, 6, 3), np.uint8)] * 5], list("abcde"))


def test_callback_arguments_are_checked():
    with pytest.raises(ValueError, match="every_n_steps must be an integer >= 0"):
        VisualizationCallback(every_n_steps=-1)
    with pytest.raises(ValueError, match="num_images must be a positive integer"):
        VisualizationCallback(num_images=0)


def test_callback_writes_grids_and_logs_them_to_tensorboard(tiny_overrides, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = compose(
        [
            *tiny_overrides,
            "trainer.max_steps=2",
            "trainer.val_check_interval=2",
            "test=false",
            "validate_untrained=false",
            "callbacks.visualization.every_n_steps=1",
            "callbacks.visualization.num_images=2",
            "callbacks.visualization.columns=5",
        ]
    )
    train(cfg)

    # Steps 1 and 2 in training, the validation at step 2; none for the sanity check.
    shots = sorted(p.name for p in (tmp_path / "visualizations").glob("*.png"))
    assert shots == ["train_step0000001.png", "train_step0000002.png", "val_step0000002.png"]

    # The layout: per image, lines of `columns` panels: image, depth, normals, normals from depth, ground
    # truth, then the loss maps of every term that makes one.
    datamodule = instantiate(cfg.data)
    datamodule.setup("validate")
    batch = next(iter(datamodule.val_dataloader()))
    module, _ = load_module(tmp_path / "checkpoints" / "last.ckpt")
    with torch.no_grad():
        loss_maps = module.compute_loss(batch, module.predict_geometry(batch)).maps
    titles = ["image", "depth", "normals", "normals_from_depth", "depth_gt", "normals_gt",
              *(f"loss_{k}" for k in loss_maps)]
    assert len(loss_maps) >= 4
    H, W, C = cfg.data.height, cfg.data.width, cfg.callbacks.visualization.columns
    lines = -(-len(titles) // C)
    grid = cv2.imread(str(tmp_path / "visualizations" / "val_step0000002.png"))
    grid = cv2.cvtColor(grid, cv2.COLOR_BGR2RGB)
    assert grid.shape == (2 * lines * (TITLE_HEIGHT + H), C * W, 3)

    def tile(row, panel):
        top = (row * lines + panel // C) * (TITLE_HEIGHT + H) + TITLE_HEIGHT
        left = (panel % C) * W
        return grid[top : top + H, left : left + W]

    with torch.no_grad():
        depth = module(batch["image"])["depth"][:, 0].numpy()
    for row in range(2):
        np.testing.assert_array_equal(tile(row, 0), image_to_uint8(batch["image"][row].numpy()))
        gt_range = depth_display_range(batch["depth_gt"][row, 0].numpy())
        predicted = colorize_depth(depth[row], *gt_range)[0].astype(int)
        assert np.abs(tile(row, 1).astype(int) - predicted).max() <= 3  # same colours, up to float noise
        np.testing.assert_array_equal(tile(row, 5), normals_to_rgb(batch["normals_gt"][row].numpy()))
        # Ground-truth depth is coloured on its own display range; unknown (sky) pixels are black.
        np.testing.assert_array_equal(tile(row, 4), colorize_depth(batch["depth_gt"][row, 0].numpy())[0])
        assert (tile(row, len(titles) - 1) != 255).any()  # the last loss map, and nothing after it
        for empty in range(len(titles), lines * C):
            np.testing.assert_array_equal(tile(row, empty), 255)

    events = EventAccumulator(str(tmp_path / "tensorboard"), size_guidance={"images": 0})
    events.Reload()
    assert {"train/visualization", "val/visualization"} <= set(events.Tags()["images"])
    image_events = events.Images("val/visualization")
    assert [e.step for e in image_events] == [2]
    assert (image_events[0].height, image_events[0].width) == grid.shape[:2]
