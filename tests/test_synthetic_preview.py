"""The preview command: ``python -m selfsup_geo.data.synthetic --preview out.png``."""

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from selfsup_geo.data.synthetic.preview import colourise_depth, main

ROOT = Path(__file__).resolve().parents[1]


def test_cli_writes_a_contact_sheet(tmp_path):
    out = tmp_path / "sheet.png"
    cmd = [sys.executable, "-m", "selfsup_geo.data.synthetic", "--preview", str(out), "--n", "2",
           "--height", "32", "--width", "104", "--split", "val"]  # fmt: skip
    subprocess.run(cmd, check=True, cwd=ROOT, timeout=120, capture_output=True)
    sheet = cv2.imread(str(out))
    assert sheet.shape == (2 * 32, 3 * 104, 3)  # rows of image | inverse depth | normals
    assert sheet[:, :104].std() > 5  # not blank


def test_preview_rejects_bad_arguments(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["--preview", str(tmp_path / "x.png"), "--n", "0"])
    assert "--n" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--preview", str(tmp_path / "x.png"), "--plain-share", "2"])
    assert "plain_share must be a number in [0, 1]" in capsys.readouterr().err


def test_plain_share_flattens_the_contact_sheet(tmp_path):
    sheets = []
    for share in ("0", "1"):
        out = tmp_path / f"sheet_{share}.png"
        main(["--preview", str(out), "--n", "1", "--height", "32", "--width", "104", "--clean", "--plain-share", share])
        sheets.append(cv2.imread(str(out)).astype(np.float64))
    textured, plain = sheets
    assert np.array_equal(textured[:, 104:], plain[:, 104:])  # the same geometry: depth and normals
    assert np.abs(np.diff(plain[:, :104], axis=1)).mean() < np.abs(np.diff(textured[:, :104], axis=1)).mean()


def test_colourise_depth_paints_sky_black():
    depth = np.array([[0.0, 2.0], [10.0, 50.0]], np.float32)
    rgb = colourise_depth(depth)
    assert rgb.shape == (2, 2, 3) and rgb.dtype == np.uint8
    assert np.all(rgb[0, 0] == 0) and rgb[0, 1].sum() > rgb[1, 1].sum()  # near is bright
