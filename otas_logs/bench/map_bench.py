"""``otas-logs bench map``: OTAS Spatial time and memory for a number of views.

Views are a few rendered sample frames cycled along the drive's poses (so depth, colour and the
map's extent are realistic, frames are not all distinct); each count runs the whole pipeline,
keyframe encoding to the finished voxel map, with the stage split of ``OtasSpatial``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from otas_logs.bench.reader_bench import peak_rss_mb
from otas_logs.config.preset import Preset, SpatialConfig
from otas_logs.frames.records import Frame, SourceTopics
from otas_logs.models.build import EncoderSet
from otas_logs.progress import Progress
from otas_logs.sample import SampleOptions, SampleRig
from otas_logs.stages.spatial import OtasSpatial

__all__ = ["MapBenchResult", "bench_views", "format_map_bench", "run_map_bench"]


@dataclass(frozen=True)
class MapBenchResult:
    views: int
    window: int
    grid_size: int
    device: str
    seconds: float
    stage_seconds: dict[str, float]
    voxels: int
    peak_rss_mb: float  # of the process so far (it never decreases; counts run in ascending order)
    peak_cuda_mb: float | None  # of this run
    spilled: int = 0  # keyframes whose records went to disk

    def to_json_dict(self) -> dict[str, object]:
        return {**self.__dict__, "views_per_s": self.views / self.seconds}


def bench_views(count: int, width: int, height: int, *, distinct: int = 4) -> list[Frame]:

    frames_in_drive = max(count, distinct)
    rig = SampleRig.build(SampleOptions(frames=frames_in_drive, width=width, height=height))
    step = frames_in_drive // distinct
    rendered = [rig.render(rig.color_stamp_ns(i * step), with_color=True) for i in range(distinct)]
    # one depth array per distinct view, shared: the views must not cost the benchmark's memory
    depths = [np.where(np.isfinite(v.depth_m), v.depth_m, np.nan).astype(np.float32) for v in rendered]
    topics = SourceTopics("/camera/color/image_raw", "/camera/depth", "/camera/color/camera_info", None)
    frames = []
    for i in range(count):
        view = rendered[i % distinct]
        assert view.rgb is not None, "rendered with_color"
        stamp = rig.color_stamp_ns(i)
        depth = depths[i % distinct]
        frames.append(
            Frame(
                index=i,
                stamp_ns=stamp,
                rgb=view.rgb,
                depth_m=depth,
                intrinsics=rig.intrinsics,
                world_from_camera=rig.world_from_camera(stamp),
                frame_id="camera",
                world_frame="odom",
                depth_stamp_ns=stamp,
                info_stamp_ns=stamp,
                topics=topics,
            )
        )
    return frames


def run_map_bench(
    preset: Preset,
    encoders: EncoderSet,
    counts: list[int],
    *,
    width: int,
    height: int,
    spill_dir: Path | None = None,
    progress: Progress | None = None,
    notify: Callable[[str], None] | None = None,
) -> list[MapBenchResult]:
    """Time OTAS Spatial from keyframe encoding to the finished voxel map, once per view count.

    Each count runs in ascending order (so the process's peak RSS is each count's own), after one
    uncounted warm-up batch; keyframes past ``runtime.keyframe_memory_mb`` spill to ``spill_dir``.

    Args:
        preset: The spatial preset (its batch size, window and grid size are used).
        encoders: The loaded models, on the device that is measured.
        counts: The numbers of views to map, one run each.
        width: Width of the rendered views, in pixels.
        height: Height of the rendered views, in pixels.
        spill_dir: Where spilled keyframes go (None: the system's temporary folder).
        progress: Where keyframes done are reported, or None.
        notify: Told of each run's memory plan (a line of text), or None.

    Returns:
        One result per count, in ascending order of views.
    """
    device = encoders.runtime.device
    frames = bench_views(max(counts), width, height)
    batch = preset.runtime.batch_size
    window = (preset.spatial or SpatialConfig()).window
    with OtasSpatial(preset, encoders, spill_dir=spill_dir) as warm:
        warm.add(frames[: min(batch, len(frames))])
        warm.finish()
    results = []
    for count in sorted(counts):
        if device.type == "cuda":
            torch.cuda.reset_peak_memory_stats(device)
        pipeline = OtasSpatial(
            preset, encoders, expected_keyframes=count, spill_dir=spill_dir, progress=progress, notify=notify
        )
        start = time.perf_counter()
        with pipeline:
            for i in range(0, count, batch):
                pipeline.add(frames[i : min(i + batch, count)])
            spilled = pipeline.store.spilled_total
            voxels = pipeline.finish()
        encoders.runtime.synchronize()
        seconds = time.perf_counter() - start
        cuda = torch.cuda.max_memory_allocated(device) / 2**20 if device.type == "cuda" else None
        results.append(
            MapBenchResult(
                count,
                window,
                preset.alignment.grid_size,
                str(device),
                seconds,
                dict(pipeline.times.seconds),
                len(voxels),
                peak_rss_mb(),
                cuda,
                spilled,
            )
        )
    return results


def format_map_bench(results: list[MapBenchResult]) -> str:
    """Format map benchmark results as a table for the terminal.

    Args:
        results: At least one result, as :func:`run_map_bench` returns them.

    Returns:
        One line per result (seconds, views/s, stage split, voxels, peak RSS and CUDA MB, spilled
        keyframes) under a header, and a closing line with the grid size, window and device.
    """
    lines = [
        f"{'views':>6} {'s':>8} {'views/s':>8}  split (s)                                        "
        f"{'voxels':>8} {'RSS MB':>7} {'CUDA MB':>8} {'spilled':>7}"
    ]
    for r in results:
        split = " ".join(f"{k} {v:.2f}" for k, v in r.stage_seconds.items())
        cuda = "-" if r.peak_cuda_mb is None else f"{r.peak_cuda_mb:.0f}"
        lines.append(
            f"{r.views:6d} {r.seconds:8.2f} {r.views / r.seconds:8.2f}  {split:<48} {r.voxels:8d} "
            f"{r.peak_rss_mb:7.0f} {cuda:>8} {r.spilled:7d}"
        )
    first = results[0]
    lines.append(
        f"d={first.grid_size}, window {first.window or 'all views'}, {first.device}; "
        "RSS is the process peak so far"
    )
    return "\n".join(lines)
