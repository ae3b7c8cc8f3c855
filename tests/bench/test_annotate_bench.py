"""bench annotate: end to end against model-only time on a generated log, which is removed after."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from otas_logs.cli import main


def test_bench_annotate_times_both_runs_of_the_same_frames(tmp_path, capsys) -> None:
    work = tmp_path / "bench"
    code = _bench_annotate(work, frames=4, size="160x120", extra=("--json",))
    captured = capsys.readouterr()
    assert code == 0, captured.err
    row = json.loads(captured.out)
    assert row["frames"] == 4 and (row["width"], row["height"]) == (160, 120) and row["batch_size"] == 2
    assert row["model_only_s"] > 0 and row["end_to_end_s"] > 0
    assert row["ratio"] == pytest.approx(row["end_to_end_s"] / row["model_only_s"])
    assert 0 < row["models_in_run_s"] <= row["end_to_end_s"]
    assert row["target"] == 1.25
    assert list(work.iterdir()) == []  # the generated log and its annotation are gone


def test_bench_annotate_prints_the_ratio_against_the_target(tmp_path, capsys) -> None:
    code = _bench_annotate(tmp_path, frames=2, size="64x48")
    out = capsys.readouterr().out
    assert code == 0
    assert "end-to-end / model-only:" in out and "target <= 1.25" in out and "2 frames of 64x48" in out


def _bench_annotate(work: Path, *, frames: int, size: str, extra: tuple[str, ...] = ()) -> int:
    """``otas-logs bench annotate`` with random weights on the CPU, no refinement, batches of 2."""
    common = ["--no-refine", "--weights", "random", "--device", "cpu", "--set", "runtime.batch_size=2"]
    sized = ["--frames", str(frames), "--size", size, "--dir", str(work)]
    return main(["bench", "annotate", *common, *sized, *extra])
