"""``otas-logs bench cameras``: one ``annotate --camera all`` against one run per camera.

The generated log is the sample with several cameras (JPEG colour). ``otas-logs annotate`` runs as
a user would run it, each in its own process with the same model options: once over every camera
(``--camera all``) and once per camera (``--camera NAME``). Each run's wall time (process start
and model loading included: what a separate run costs) and peak resident memory (the process's
own, from ``wait4``) are measured. The target: one run of every camera costs less time than the
separate runs together (ratio < 1).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from otas_logs.errors import OtasError
from otas_logs.sample import SampleOptions, write_sample_bag
from otas_logs.sample.cameras import sample_cameras

__all__ = [
    "BENCH_PROMPT",
    "CAMERAS_TARGET",
    "CamerasBench",
    "RunCost",
    "format_cameras_bench",
    "run_cameras_bench",
]

CAMERAS_TARGET = 1.0  # one run over every camera against the sum of one run per camera
BENCH_PROMPT = ("--prompt", "road", "--prompt", "gravel", "--negative", "sky", "--negative", "grass")


@dataclass(frozen=True)
class RunCost:
    camera: str  # "all", or the camera's name
    frames: int
    seconds: float  # wall time of the whole process
    peak_rss_mb: float

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.seconds if self.seconds else 0.0


@dataclass(frozen=True)
class CamerasBench:
    cameras: int
    frames: int  # per camera
    width: int
    height: int
    model_args: tuple[str, ...]
    together: RunCost
    alone: tuple[RunCost, ...]

    @property
    def ratio(self) -> float:
        return self.together.seconds / sum(r.seconds for r in self.alone)

    def to_json_dict(self) -> dict[str, object]:
        return {**asdict(self), "ratio": self.ratio, "target": CAMERAS_TARGET}


def run_cameras_bench(
    model_args: tuple[str, ...], *, cameras: int, frames: int, width: int, height: int, work_dir: Path
) -> CamerasBench:
    """Write the sample with ``cameras`` cameras of ``frames`` frames in ``work_dir``, then time
    ``otas-logs annotate`` over all of them and over each one (``model_args``: --preset, ...)."""

    work_dir.mkdir(parents=True, exist_ok=True)
    log, out = work_dir / "bench-cameras.mcap", work_dir / "bench-cameras.otas.mcap"
    options = SampleOptions(frames=frames, width=width, height=height, compressed=True, cameras=cameras)
    names = [c.namespace for c in sample_cameras(cameras)]
    try:
        write_sample_bag(log, options, overwrite=True)
        together = _run(log, out, "all", model_args)
        alone = tuple(_run(log, out, name, model_args) for name in names)
    finally:
        log.unlink(missing_ok=True)
        out.unlink(missing_ok=True)
    return CamerasBench(cameras, frames, width, height, model_args, together, alone)


def _run(log: Path, out: Path, camera: str, model_args: tuple[str, ...]) -> RunCost:
    argv = [sys.executable, "-m", "otas_logs", "annotate", str(log), "-o", str(out), "--camera", camera]
    argv += [*model_args, *BENCH_PROMPT, "--overwrite"]
    with tempfile.TemporaryFile("w+") as stdout, tempfile.TemporaryFile("w+") as stderr:
        start = time.perf_counter()
        process = subprocess.Popen(argv, stdout=stdout, stderr=stderr, text=True)
        _, status, usage = os.wait4(process.pid, 0)  # the child's own peak memory, not a running max
        seconds = time.perf_counter() - start
        process.returncode = code = os.waitstatus_to_exitcode(status)
        stdout.seek(0)
        stderr.seek(0)
        said, errors = stdout.read(), stderr.read()
    if code != 0:
        last = (errors.strip().splitlines() or ["no message"])[-1]
        raise OtasError(f"bench cameras: annotating camera {camera} failed (exit {code}): {last}")
    done = re.search(r"annotated (\d+) frames", said)
    return RunCost(camera, int(done.group(1)) if done else 0, seconds, usage.ru_maxrss / 1024)


def format_cameras_bench(r: CamerasBench) -> str:
    verdict = "ok" if r.ratio < CAMERAS_TARGET else "over"
    rows = [("--camera all", r.together), *((f"--camera {c.camera}", c) for c in r.alone)]
    width = max(len(label) for label, _ in rows)
    lines = [
        f"{r.cameras} cameras x {r.frames} frames of {r.width}x{r.height} (sample, JPEG); "
        f"annotate {' '.join(r.model_args)}, one process per run"
    ]
    lines += [
        f"  {label:<{width}}  {c.seconds:7.2f} s  {c.frames_per_s:6.2f} frames/s  "
        f"peak RSS {c.peak_rss_mb:6.0f} MB"
        for label, c in rows
    ]
    separate = sum(c.seconds for c in r.alone)
    lines.append(f"  {'one run per camera':<{width}}  {separate:7.2f} s")
    lines.append(f"one run / one run per camera: {r.ratio:.2f} (target < {CAMERAS_TARGET:g}: {verdict})")
    return "\n".join(lines)
