"""bench cameras: one annotate over every camera against one per camera, each in its own process.

A whole benchmark is 1 + N model-loading processes (over half a minute here); the tests run one
real annotate process through the benchmark's runner and check the sums and verdict apart."""

from __future__ import annotations

import json

import pytest

from otas_logs.bench.cameras_bench import CamerasBench, RunCost, _run, format_cameras_bench
from otas_logs.cli import main

MODELS = ("--no-refine", "--weights", "random", "--device", "cpu", "--set", "runtime.batch_size=2")


def test_a_run_is_a_real_annotate_process_with_its_own_peak_memory(tmp_path) -> None:
    from otas_logs.sample import SampleOptions, write_sample_bag

    log = write_sample_bag(
        tmp_path / "two.mcap", SampleOptions(frames=2, width=64, height=48, cameras=2)
    ).path
    cost = _run(log, tmp_path / "out.mcap", "/camera_left", MODELS)
    assert cost.camera == "/camera_left" and cost.frames == 2 and cost.seconds > 0
    assert cost.peak_rss_mb > 100  # a process that loaded torch and the models, not this one's share
    assert (tmp_path / "out.mcap").exists()
    with pytest.raises(Exception, match=r"annotating camera /nowhere failed \(exit 2\): error: .*/nowhere"):
        _run(log, tmp_path / "out.mcap", "/nowhere", MODELS)


def test_the_verdict_compares_one_run_with_the_runs_per_camera_together() -> None:
    together = RunCost("all", 6, 9.0, 1700.0)
    alone = (RunCost("/camera", 3, 6.0, 1650.0), RunCost("/camera_left", 3, 6.0, 1660.0))
    bench = CamerasBench(2, 3, 64, 48, MODELS, together, alone)
    assert bench.ratio == pytest.approx(0.75)
    text = format_cameras_bench(bench)
    assert "one run / one run per camera: 0.75 (target < 1: ok)" in text
    assert "--camera /camera_left" in text and "12.00 s" in text
    slow = CamerasBench(2, 3, 64, 48, MODELS, RunCost("all", 6, 13.0, 1700.0), alone)
    assert "(target < 1: over)" in format_cameras_bench(slow)
    row = json.loads(json.dumps(bench.to_json_dict()))
    assert row["ratio"] == pytest.approx(0.75) and row["alone"][1]["camera"] == "/camera_left"


def test_bench_cameras_says_a_bad_model_option_once(tmp_path, capsys) -> None:
    assert main(["bench", "cameras", "--preset", "nonesuch", "--dir", str(tmp_path)]) == 2
    assert "nonesuch" in capsys.readouterr().err and list(tmp_path.iterdir()) == []
