"""The benchmark scripts run (on tiny inputs, one repeat): they are not tests of speed, but a change that breaks one
should fail here rather than in front of the next person who measures."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SMALL = ["data.batch_size=1", "data.num_workers=0", "data.num_train=4", "data.num_val=2"]


def _run(script: str, *args: str) -> str:
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH=str(REPO))
    out = subprocess.run([sys.executable, str(REPO / "benchmarks" / script), *args], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=300, check=False)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


@pytest.mark.parametrize(("script", "args", "expected"), [
    ("bench_step.py", ["--steps", "1", "--warmup", "0", "--sizes", "32x96", "--", *SMALL], "loss alone / step"),
    ("bench_kernels.py", ["--size", "32x96", "--batch", "1", "--repeats", "1"], "4-level loss"),
    ("bench_loss.py", ["--size", "32x96", "--batch", "1", "--repeats", "1"], "toolkit / reference"),
    ("prior_at_truth.py", ["--batches", "1", "--size", "32x96", "--losses", "full"], "normal_direction"),
    ("photometric_stiffness.py", ["--batches", "1", "--size", "32x96", "--factors", "0.9"],
     "low-texture rise / textured rise"),
    ("overfit_one_batch.py", ["--steps", "1", "--", "data.height=32", "data.width=96"], "photometric  abs_rel"),
    ("loss_breakdown.py", ["--repeats", "1", "--size", "32x96", "--", *SMALL], "in no one term"),
    ("bench_sampling.py", ["--repeats", "1", "--sizes", "32x96"], "stacked / separate"),
    ("bench_layout.py", ["--sizes", "32x96", "--steps", "1", "--", *SMALL], "NHWC / NCHW"),
    ("bench_loss_speedup.py", ["--old", str(REPO), "--sizes", "32x96", "--rounds", "1", "--repeats", "1", "--",
                               *SMALL], "relative difference 0.0e+00"),
    ("bench_renderer.py", ["--cache", "--n", "8", "--sizes", "32x96", "--step", "1"], "data raw"),
    ("bench_renderer.py", ["--views", "--n", "1", "--sizes", "16x52", "32x104"], "fixed per view"),
    ("bench_renderer.py", ["--kernels", "--n", "2", "--sizes", "32x96"], "same tensors: True"),
    ("bench_renderer.py", ["--cast", "--n", "2", "--sizes", "32x96"], "byte for byte: True"),
    ("bench_sensor_noise.py", ["--sizes", "16x52", "--images", "1", "--repeats", "1"], "kurtosis"),
    ("profile_step.py", ["--runs", "1", "--top", "3", "data.height=32", "data.width=96", *SMALL], "full / nets-only"),
])
def test_benchmark_script_runs(script, args, expected):
    assert expected in _run(script, *args)


def test_renderer_speedup_and_its_report(tmp_path):
    """bench_renderer_speedup.py against this tree itself (paired ratios printed), then its per-round CSV and PNG."""
    text = _run("bench_renderer_speedup.py", "--old", str(REPO), "--sizes", "16x52", "--rounds", "2", "--n", "1")
    assert "paired cpu ratio: median" in text
    output = tmp_path / "speedup.txt"
    output.write_text(text)
    _run("renderer_speedup_report.py", str(output), "--out", str(tmp_path / "speedup.csv"))
    rows = (tmp_path / "speedup.csv").read_text().splitlines()
    assert rows[0].startswith("run,size,what,round") and len(rows) == 1 + 2 * 2  # dataset and render, 2 rounds
    assert (tmp_path / "images" / "speedup.png").is_file()


def test_sweep_report_tabulates_finished_unfinished_and_failed_trials(tmp_path):
    rows = {0: ("1.5", "0.27"), 1: ("29.4", None), 2: ("8.2", "1.03")}
    for n, (weight, abs_rel) in rows.items():
        trial = tmp_path / f"trial_{n}"
        (trial / ".hydra").mkdir(parents=True)
        (trial / ".hydra" / "overrides.yaml").write_text(
            f"- loss.terms.inv_depth_smoothness.weight={weight}\n- hparams_search=baseline_weights\n")
        if abs_rel:
            (trial / "metrics.yaml").write_text(f"val/abs_rel: {abs_rel}\ntrain/global_step: 600\n")
    (tmp_path / "trial_1" / "failed.txt").write_text("killed")
    text = _run("sweep_report.py", str(tmp_path))
    lines = [line for line in text.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert [line.split(" | ")[0] for line in lines] == ["| 0", "| 2", "| 1"]  # best first, failed last
    assert "failed" in lines[-1] and (tmp_path / "trials.csv").exists() and (tmp_path / "trials.png").exists()


@pytest.mark.slow
def test_gpu_bench_cpu_smoke_runs_every_section(tmp_path):
    """The device script (benchmarks/gpu_check.sh runs it on an accelerator) end to end on the CPU, tiny: both
    precisions in both memory formats, a larger batch, the data check's two passes, DDP over gloo with 2 ranks."""
    out = tmp_path / "gpu_bench.json"
    text = _run("gpu_bench.py", "--device", "cpu", "--model", "small", "--size", "64x192", "--batch", "2",
                "--steps", "2", "--warmup", "0", "--channels-last", "both", "--goal-batches", "4",
                "--workers", "1", "--data-seconds", "120", "--data-samples", "6", "--cache-dir", str(tmp_path / "cache"),
                "--ddp-procs", "2", "--ddp-steps", "1", "--ddp-seconds", "200", "--json", str(out))
    for heading in ("## Precisions and memory formats", "## channels_last / contiguous", "## Larger batches",
                    "## Data check", "## DDP on one node", "## Goal"):
        assert heading in text
    assert "| bf16 | channels_last |" in text and "| fp32 | contiguous |" in text
    assert "data is not the limit" in text or "data is the limit" in text
    report = json.loads(out.read_text())
    assert report["complete"] and report["args"]["model"] == "small" and report["torch"]
    assert {(r["precision"], r["memory_format"]) for r in report["compute"]} == {
        (p, f) for p in ("fp32", "bf16") for f in ("contiguous", "channels_last")}
    assert [r["precision"] for r in report["channels_last_ratio"]] == ["fp32", "bf16"]
    assert report["goal_batches"][0]["batch"] == 4 and "train_samples_per_s" in report["goal_batches"][0]
    data = report["data"]
    assert data["cache_misses"] == 0 and data["render"]["batches"] >= 1
    assert data["cache"]["batches"] == data["render"]["batches"]
    assert not any((tmp_path / "cache").iterdir())  # the temporary cache is gone
    ddp = report["ddp"]
    assert [g["procs"] for g in ddp["groups"]] == [1, 2] and all("error" not in g for g in ddp["groups"]), \
        ddp["groups"]  # the ranks' error, if any, in the failure message
    assert ddp["scaling"] > 0 and report["goal"]["goal_samples_per_s"] == 1000


def test_normals_by_depth_scores_every_row_of_a_checkpoint(tiny_checkpoint, tmp_path):
    out = tmp_path / "rows.csv"
    text = _run("normals_by_depth.py", str(tiny_checkpoint), "--images", "2", "--out", str(out), "--plot",
                str(tmp_path / "rows.png"), "--labels", "tiny")
    assert "| from depth, true distance 20-80 m |" in text and "| NormalNet |" in text
    rows = out.read_text().splitlines()
    assert rows[0] == "checkpoint,normals,mean_deg,median_deg,share" and len(rows) == 1 + 9
    shares = [float(r.split(",")[-1]) for r in rows[2:5]]  # the three distance bins share the scored pixels
    assert abs(sum(shares) - 1.0) < 0.02
    assert rows[1].startswith("tiny,") and (tmp_path / "rows.png").stat().st_size > 0


def test_depth_bias_writes_a_row_per_checkpoint(tiny_checkpoint, tmp_path, monkeypatch, capsys):
    import runpy  # in this process: the script is a few lines over the package, a subprocess would be its imports

    out = tmp_path / "bias.csv"
    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))  # as when run as a script: its folder first
    monkeypatch.setattr(sys, "argv", ["depth_bias.py", str(tiny_checkpoint), "--size", "32x96", "--images", "2",
                                      "--num-test", "2", "--csv", str(out)])
    runpy.run_path(str(REPO / "benchmarks" / "depth_bias.py"), run_name="__main__")
    assert "positive: too far" in capsys.readouterr().out
    header, row = out.read_text().splitlines()
    assert header == "run,all,low_texture,textured,low_texture_tilted,tilted,fronto,near,far,abs_rel,abs_rel_median_scaled"
    assert all(abs(float(v)) < 5 for v in row.split(",")[1:2])  # a finite log ratio overall


def test_main_job_report_reads_runs_and_time_files(tmp_path):
    for name, wall, abs_rel in (("old", "16:15.29", 0.296), ("new", "8:21.09", 0.252)):
        run = tmp_path / name
        (run / "csv").mkdir(parents=True)
        (run / "csv" / "metrics.csv").write_text(
            f"step,val/abs_rel,val/normals_net_mean,val/normals_from_depth_mean,train/loss\n"
            f"9,,,,0.5\n99,0.7,61.0,71.0,\n199,{abs_rel},53.0,60.0,\n")
        (run / "metrics.yaml").write_text(f"untrained/abs_rel: 1.04\ntest/abs_rel: {abs_rel + 0.02}\n")
        (tmp_path / f"{name}.time").write_text(
            f"\tUser time (seconds): 100.5\n\tSystem time (seconds): 4.5\n"
            f"\tElapsed (wall clock) time (h:mm:ss or m:ss): {wall}\n")
    out = tmp_path / "report.csv"
    text = _run("main_job_report.py", "--run", f"old={tmp_path / 'old'}", "--run", f"new={tmp_path / 'new'}",
                "--out", str(out))
    assert "new: wall 501 s (0.514x)" in text and "final val/abs_rel 0.2520" in text
    rows = out.read_text().splitlines()
    assert len(rows) == 1 + 2 * 3 and rows[1].startswith("old,0,1.04") and out.with_suffix(".png").exists()


def test_plane_winners_finds_the_fronto_parallel_plane_where_it_is_right(tiny_checkpoint, tmp_path, monkeypatch,
                                                                        capsys):
    import csv
    import importlib
    import runpy

    import torch
    from _analytic import plane_sequence

    monkeypatch.syspath_prepend(str(REPO / "benchmarks"))
    winners = importlib.import_module("plane_winners")
    s = plane_sequence(32, 96, tilt=35.0)
    inv, normals, K = s["inv_depth"], s["normals"], s["K"]
    # a tilted plane with its own normals: N's plane is exact, the fronto-parallel one wins nowhere
    assert winners.fronto_wins(inv, normals, K)[:, :, :-1, :-1].max() == 0
    # a fronto-parallel depth (constant) under the tilted normals: the fixed plane wins at every pair
    flat = winners.fronto_wins(torch.full_like(inv, 0.2), normals, K)
    assert flat[:, 0, :, :-1].min() == 1 and flat[:, 1, :-1, :].min() == 1
    rules = winners.winner_masks(flat, [1])
    assert rules["both"].all() and rules["vote_r1"].all()

    out = tmp_path / "winners.csv"
    monkeypatch.setattr(sys, "argv", ["plane_winners.py", str(tiny_checkpoint), "--size", "32x96", "--images", "2",
                                      "--num-test", "2", "--vote-radii", "1", "--csv", str(out)])
    runpy.run_path(str(REPO / "benchmarks" / "plane_winners.py"), run_name="__main__")
    assert "fronto-parallel plane wins" in capsys.readouterr().out
    rows = {r["rule"]: r for r in csv.DictReader(out.open())}
    assert set(rows) == {"NormalNet", "both", "vote_r1"}
    assert all(0 <= float(rows[r][f"wins_{k}"]) <= 1 for r in ("both", "vote_r1") for k in ("tilted", "fronto"))
