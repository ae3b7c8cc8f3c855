"""``otas-logs bench annotate``: annotate end to end against the models alone, on a generated log.

The same frames are timed twice with the same loaded models: once model-only (decoded beforehand,
OTAS 2D in batches as annotate runs it, nothing written), once as ``annotate`` (reader, models and
writer threads, the output MCAP). Their ratio is what reading, decoding and writing cost beyond the
models; the target is <= 1.25 (issue 18). One warm-up batch precedes both and is not counted.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from otas_logs.bench.reader_bench import peak_rss_mb, write_bench_log
from otas_logs.config.preset import Preset
from otas_logs.frames.reader import FrameReader
from otas_logs.jobs.annotate import AnnotateRequest, annotate
from otas_logs.models.build import EncoderSet
from otas_logs.stages.pipeline import Otas2D
from otas_logs.stages.prompting import PromptSet

__all__ = ["E2E_TARGET", "AnnotateBench", "format_annotate_bench", "run_annotate_bench"]

E2E_TARGET = 1.25  # annotate end to end over model-only time


@dataclass(frozen=True)
class AnnotateBench:
    preset: str
    refiner: str
    device: str
    precision: str
    frames: int
    width: int
    height: int
    batch_size: int
    model_only_s: float
    end_to_end_s: float
    models_in_run_s: float  # the stage times annotate itself reports (slowed by the other threads)
    peak_rss_mb: float

    @property
    def ratio(self) -> float:
        return self.end_to_end_s / self.model_only_s

    def to_json_dict(self) -> dict[str, object]:
        return {**asdict(self), "ratio": self.ratio, "target": E2E_TARGET}


def run_annotate_bench(
    preset: Preset,
    encoders: EncoderSet,
    prompts: PromptSet,
    *,
    frames: int,
    width: int,
    height: int,
    work_dir: Path,
) -> AnnotateBench:
    """Generate a JPEG log of ``frames`` frames in ``work_dir``, then time both runs on it."""

    work_dir.mkdir(parents=True, exist_ok=True)
    log, out = work_dir / "bench-annotate.mcap", work_dir / "bench-annotate.otas.mcap"
    try:
        write_bench_log(log, frames=frames, width=width, height=height, compressed=True)
        images = [f.rgb for f in FrameReader(log)]
        batch = preset.runtime.batch_size
        pipeline = Otas2D(preset, encoders, prompts, full_similarity=True)  # what annotate runs
        pipeline.run(np.stack(images[:batch]))  # warm-up, for both runs
        start = time.perf_counter()
        for first in range(0, len(images), batch):
            pipeline.run(np.stack(images[first : first + batch]))
        encoders.runtime.synchronize()
        model_only = time.perf_counter() - start
        del images
        report = annotate(AnnotateRequest(log, out, overwrite=True), preset, encoders, prompts)
    finally:
        log.unlink(missing_ok=True)
        out.unlink(missing_ok=True)
    return AnnotateBench(
        preset=preset.name,
        refiner=preset.refine.refiner if encoders.refiner is not None else "none",
        device=str(encoders.runtime.device),
        precision=encoders.runtime.precision_name,
        frames=report.frames,
        width=width,
        height=height,
        batch_size=preset.runtime.batch_size,
        model_only_s=model_only,
        end_to_end_s=report.seconds,
        models_in_run_s=report.model_seconds,
        peak_rss_mb=peak_rss_mb(),
    )


def format_annotate_bench(r: AnnotateBench) -> str:
    verdict = "ok" if r.ratio <= E2E_TARGET else "over"
    return (
        f"preset {r.preset} (refiner {r.refiner}), {r.frames} frames of {r.width}x{r.height} in batches of "
        f"{r.batch_size}, {r.device} {r.precision}\n"
        f"model-only {r.model_only_s:.2f} s ({r.frames / r.model_only_s:.2f} frames/s), "
        f"annotate {r.end_to_end_s:.2f} s ({r.frames / r.end_to_end_s:.2f} frames/s; "
        f"its model stages {r.models_in_run_s:.2f} s)\n"
        f"end-to-end / model-only: {r.ratio:.2f} (target <= {E2E_TARGET}: {verdict}), "
        f"peak RSS {r.peak_rss_mb:.0f} MB"
    )
