from __future__ import annotations

import pytest

from otas_logs.bench.reader_bench import run_reader_bench, write_bench_log
from otas_logs.cli import main
from otas_logs.frames import FrameReader


def test_reader_bench_measures_both_paths_on_the_same_frames(tmp_path):
    path = tmp_path / "bench.mcap"
    write_bench_log(path, frames=10, width=64, height=48, compressed=True, distinct=2)
    assert sum(1 for _ in FrameReader(path)) == 10
    baseline, reader = run_reader_bench(path)
    assert baseline.frames == reader.frames == 10
    assert baseline.seconds > 0 and reader.peak_rss_mb > 0 and reader.file_mb > 0


def test_bench_cli(tmp_path, capsys):
    assert (
        main(
            [
                "bench",
                "reader",
                "--frames",
                "8",
                "--size",
                "64x48",
                "--dir",
                str(tmp_path),
                "--formats",
                "raw",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "baseline" in out and "reader / baseline time" in out


def test_model_bench_reports_stages_throughput_and_memory(capsys):
    import json

    args = ["bench", "--preset", "small", "--no-refine", "--weights", "random", "--device", "cpu"]
    assert main([*args, "--size", "160x120", "--frames", "3", "--json", "--set", "runtime.batch_size=2"]) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    assert set(result["stage_ms_per_frame"]) == {"dino", "clip", "reduce_cluster", "pool_prompt", "refine"}
    assert result["stage_ms_per_frame"]["dino"] > 0 and result["stage_ms_per_frame"]["refine"] == 0
    assert result["frames"] == 3 and result["frames_per_s"] > 0 and result["peak_rss_mb"] > 0
    assert result["weights"] == "random" and result["precision"] == "fp32"
    assert "random weights" in captured.err


def test_prompt_bench_times_full_runs_and_leaves_no_output(sample_bag, tmp_path, capsys):
    import json

    annotated, work = tmp_path / "a.mcap", tmp_path / "work"
    models = ["--weights", "random", "--device", "cpu", "--no-refine"]
    args = [
        "annotate",
        str(sample_bag),
        "-o",
        str(annotated),
        *models,
        "--prompt",
        "road",
        "--max-frames",
        "3",
    ]
    assert main(args) == 0
    capsys.readouterr()
    bench = ["bench", "prompt", str(annotated), *models, "--repeat", "2", "--dir", str(work), "--json"]
    assert main(bench) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["frames"] == 3 and len(result["seconds"]) == 2
    assert result["best_frames_per_s"] >= result["median_frames_per_s"] > 0
    assert list(work.iterdir()) == []


def test_map_bench_splits_the_stages_for_each_view_count(random_encoders):
    from otas_logs.bench.map_bench import format_map_bench, run_map_bench
    from otas_logs.config import load_preset

    preset = load_preset("spatial", ("alignment.grid_size=16", "runtime.batch_size=2", "spatial.window=2"))
    results = run_map_bench(preset, random_encoders, [4, 2], width=64, height=48)
    assert [r.views for r in results] == [2, 4]  # ascending: the process's peak is each count's own
    assert [r.spilled for r in results] == [0, 0]
    for r in results:
        stages = {"encoders", "geometry", "covariance", "projection", "kmeans", "pooling", "voxelisation"}
        assert set(r.stage_seconds) == stages
        assert r.voxels > 0 and r.seconds >= sum(r.stage_seconds.values()) * 0.5
    assert "views/s" in format_map_bench(results)


def test_bench_group_options_before_a_subcommand_are_refused_not_dropped(capsys):
    """Before: `bench --preset nope map` ran the map benchmark with its default preset, exit 0."""
    from otas_logs.cli import main

    assert main(["bench", "--preset", "nope", "--frames", "2", "map", "--views", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bench --preset --frames: options of the model benchmark" in err[0]
    assert "after 'map'" in err[0]


def test_bench_all_quick_prints_one_table_of_every_benchmark(tmp_path, monkeypatch, capsys):
    import json
    import tempfile

    monkeypatch.chdir(tmp_path)
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))  # where the suite's temporary folder goes
    # as scripts/gpu-bench.sh calls it with `--device cpu --quick` (tested below): the last --device wins
    assert main(["bench", "all", "--device", "cuda", "--device", "cpu", "--quick", "--json"]) == 0
    captured = capsys.readouterr()
    rows = json.loads(captured.out)
    assert [(r["benchmark"], r["batch"]) for r in rows[:2]] == [("model", 1), ("model", 4)]
    assert {r["benchmark"] for r in rows} == {"model", "map", "annotate"}
    assert all(r["frames_per_s"] > 0 and r["peak_mb"] > 0 for r in rows)
    assert "end-to-end/model" in rows[-1]["note"] and "no refinement" in rows[0]["note"]
    assert "random weights" in captured.err and captured.err.count("bench all: ") == len(rows)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tmp"]  # nothing in the working folder
    assert not list(scratch.glob("otas-bench-*"))  # its temporary folder is gone (torch keeps caches there)

    from otas_logs.bench.suite import SuiteRow, format_suite

    table = format_suite([SuiteRow(**r) for r in rows]).splitlines()
    assert table[0].split()[:6] == ["benchmark", "preset", "refine", "batch", "precision", "size"]
    assert len(table) == len(rows) + 1 and table[3].startswith("map")


def test_bench_all_full_plan_covers_the_2d_presets_batches_and_precisions():
    import torch

    from otas_logs.bench.suite import _plan
    from otas_logs.config.preset import load_preset, preset_names

    plan = _plan(torch.device("cpu"), quick=False)
    two_d = {n for n in preset_names() if load_preset(n).spatial is None}
    assert plan.presets[0] == "small" and set(plan.presets) == two_d and "spatial" not in plan.presets
    assert plan.refine == (False, True) and plan.batches == (1, 4, 16) and plan.precisions[0] == "fp32"
    assert (plan.width, plan.height, plan.map_counts) == (1280, 720, (10, 50, 250)) and plan.annotate_refine


@pytest.mark.slow
def test_gpu_bench_script_tees_the_table_of_bench_all_into_the_callers_folder(tmp_path):
    """scripts/gpu-bench.sh: `otas-logs bench all --device cuda ARGS` of the checkout's .venv, its
    table on stdout and in bench-all-*.txt in the caller's folder. Run here with a stand-in
    otas-logs that prints its arguments as the table: bench all itself is tested above (as a
    subprocess it rebuilt every model, 35 s)."""
    import os
    import shutil
    import subprocess
    from pathlib import Path

    checkout = tmp_path / "checkout"
    (checkout / "scripts").mkdir(parents=True)
    shutil.copy(Path(__file__).resolve().parents[1] / "scripts" / "gpu-bench.sh", checkout / "scripts")
    stand_in = checkout / ".venv" / "bin" / "otas-logs"
    stand_in.parent.mkdir(parents=True)
    stand_in.write_text(
        '#!/usr/bin/env bash\necho "benchmark preset refine"\necho "model $*"\necho progress >&2\n'
    )
    stand_in.chmod(0o755)
    caller = tmp_path / "caller"
    caller.mkdir()
    done = subprocess.run(
        ["bash", str(checkout / "scripts" / "gpu-bench.sh"), "--device", "cpu", "--quick"],
        cwd=caller,
        env=dict(os.environ),
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [
        "benchmark preset refine",
        "model bench all --device cuda --device cpu --quick",
    ]
    (saved,) = caller.glob("bench-all-*.txt")
    assert saved.read_text() == done.stdout and f"table saved in {saved}" in done.stderr
    assert "progress" in done.stderr and sorted(p.name for p in caller.iterdir()) == [saved.name]


def test_storage_bench_counts_what_each_read_fetches(s3_store, sample_bag, capsys):
    from otas_logs.bench.storage_bench import run_storage_bench
    from otas_logs.storage.urls import ObjectUrl

    url = ObjectUrl(s3_store.put(sample_bag, f"s3://{s3_store.bucket()}/logs/sample.mcap"))
    rows = {(r.what, r.where): r for r in run_storage_bench(url, sample_bag, slice_fraction=0.25)}
    size = sample_bag.stat().st_size
    assert rows["download", "remote"].fetched_bytes == 0  # a plain download, not a range read
    assert rows["info", "remote"].requests == 2  # the two ends: the summary is in the tail
    assert rows["full", "remote"].fetched_bytes >= size
    assert rows["full", "remote"].frames == rows["full", "local"].frames == 12
    assert 0 < rows["slice", "remote"].frames == rows["slice", "local"].frames < 12
    assert all(r.requests == r.fetched_bytes == 0 for (_, where), r in rows.items() if where == "local")
    assert main(["bench", "storage", str(url), "--local", str(sample_bag)]) == 0
    table = capsys.readouterr().out
    assert "download" in table and "slice" in table and "% of log" in table
    assert main(["bench", "storage", str(sample_bag)]) == 2  # a local path is no object
