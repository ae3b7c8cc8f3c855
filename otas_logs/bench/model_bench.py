"""``otas-logs bench --preset ...``: per-stage time, frames/s and peak memory of OTAS 2D.

Runs the real architectures (random weights unless told otherwise) on synthetic frames of the
requested size. The first batch warms up (text embeddings, allocator, kernels) and is not counted.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np
import torch

from otas_logs.bench.reader_bench import peak_rss_mb
from otas_logs.config.preset import Preset
from otas_logs.models.build import EncoderSet, build_encoders
from otas_logs.models.runtime import Runtime
from otas_logs.models.weights import WeightsSource
from otas_logs.stages.pipeline import STAGES, Otas2D
from otas_logs.stages.prompting import PromptSet

__all__ = [
    "BENCH_PROMPTS",
    "ModelBenchResult",
    "bench_encoders",
    "format_bench",
    "run_model_bench",
    "synthetic_frames",
]

BENCH_PROMPTS = PromptSet.single(("road", "gravel"), ("sky", "grass"))


@dataclass(frozen=True)
class ModelBenchResult:
    preset: str
    device: str
    precision: str
    weights: str
    width: int
    height: int
    frames: int
    batch_size: int
    refiner: str
    torch_threads: int
    stage_ms_per_frame: dict[str, float]
    seconds: float
    frames_per_s: float
    peak_rss_mb: float
    peak_cuda_mb: float | None

    def to_json_dict(self) -> dict[str, object]:
        return asdict(self)


def synthetic_frames(count: int, width: int, height: int, seed: int = 0) -> np.ndarray:
    """Smooth random colour fields (not white noise, so clustering does realistic work)."""
    rng = np.random.default_rng(seed)
    coarse = torch.from_numpy(rng.random((count, 3, 12, 16), dtype=np.float32))
    smooth = torch.nn.functional.interpolate(
        coarse, size=(height, width), mode="bicubic", align_corners=False
    )
    noise = torch.from_numpy(rng.normal(0.0, 0.03, (count, 3, height, width)).astype(np.float32))
    return ((smooth + noise).clamp(0, 1) * 255).to(torch.uint8).permute(0, 2, 3, 1).numpy()


def run_model_bench(
    preset: Preset, weights: WeightsSource, runtime: Runtime, *, width: int, height: int, frames: int
) -> ModelBenchResult:
    """Load the preset's models and time OTAS 2D on synthetic frames (see :func:`bench_encoders`).

    Args:
        preset: The preset whose models, batch size and refiner are measured.
        weights: Where the weights come from (random unless told otherwise).
        runtime: The device and precision to run on.
        width: Width of the synthetic frames, in pixels.
        height: Height of the synthetic frames, in pixels.
        frames: How many frames are timed, after one warm-up batch that is not counted.

    Returns:
        Per-stage ms per frame, frames/s and peak memory of the run.
    """
    encoders = build_encoders(preset, weights, runtime)
    return bench_encoders(preset, encoders, width=width, height=height, frames=frames)


def bench_encoders(
    preset: Preset, encoders: EncoderSet, *, width: int, height: int, frames: int
) -> ModelBenchResult:
    """:func:`run_model_bench` with loaded models, so that one load serves several batch sizes."""
    runtime, weights = encoders.runtime, encoders.weights
    batch = preset.runtime.batch_size
    images = synthetic_frames(min(frames, batch) * 2, width, height)
    pipeline = Otas2D(preset, encoders, BENCH_PROMPTS, profile=True)
    pipeline.run(images[:batch])  # warm-up
    pipeline.times.seconds = dict.fromkeys(STAGES, 0.0)
    pipeline.times.frames = 0
    if runtime.device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(runtime.device)
    start = time.perf_counter()
    done = 0
    while done < frames:
        n = min(batch, frames - done)
        offset = (done // batch) % 2 * min(frames, batch)
        pipeline.run(images[offset : offset + n])
        done += n
    runtime.synchronize()
    seconds = time.perf_counter() - start
    return ModelBenchResult(
        preset=preset.name,
        device=str(runtime.device),
        precision=runtime.precision_name,
        weights=weights.describe(),
        width=width,
        height=height,
        frames=frames,
        batch_size=batch,
        refiner=preset.refine.refiner,
        torch_threads=torch.get_num_threads(),
        stage_ms_per_frame={k: 1000.0 * v / frames for k, v in pipeline.times.seconds.items()},
        seconds=seconds,
        frames_per_s=frames / seconds,
        peak_rss_mb=peak_rss_mb(),
        peak_cuda_mb=(
            torch.cuda.max_memory_allocated(runtime.device) / 2**20 if runtime.device.type == "cuda" else None
        ),
    )


def format_bench(r: ModelBenchResult) -> str:
    """Format a model benchmark result for the terminal.

    Args:
        r: The result of :func:`run_model_bench` or :func:`bench_encoders`.

    Returns:
        Three lines: the setup, the ms per frame of each stage, and frames/s with peak memory.
    """
    stages = "  ".join(f"{k} {v:.1f}" for k, v in r.stage_ms_per_frame.items())
    cuda = "" if r.peak_cuda_mb is None else f", peak CUDA {r.peak_cuda_mb:.0f} MB"
    return (
        f"preset {r.preset} ({r.refiner}), {r.width}x{r.height}, {r.frames} frames in batches of "
        f"{r.batch_size}, {r.device} {r.precision}, {r.torch_threads} threads, weights {r.weights}\n"
        f"ms/frame: {stages}\n"
        f"{r.frames_per_s:.2f} frames/s ({r.seconds:.2f} s), peak RSS {r.peak_rss_mb:.0f} MB{cuda}"
    )
