"""``otas-logs bench lidar``: what labelling LiDAR scans from the cameras costs, beside the models.

The sample with its LiDAR (and 1 to 3 cameras) is written to the work folder; its scans are read,
decoded and deskewed (``ScanReader``), and each is labelled from the nearest frame of every camera
(``label_points``: projection, bounds, occlusion, fusion) with constant masks: the cost does not
depend on what the masks say. Reported per scan: milliseconds of each part, points, and the share
of points a camera sees.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from otas_logs.frames.options import ReaderOptions
from otas_logs.frames.reader import FrameReader
from otas_logs.frames.records import Frame
from otas_logs.frames.scans import ScanReader
from otas_logs.sample import SampleOptions, write_sample_bag
from otas_logs.sample.lidar import LIDAR_TOPIC
from otas_logs.stages.point_labels import CameraView, label_points

__all__ = ["LidarBench", "format_lidar_bench", "run_lidar_bench"]


@dataclass(frozen=True)
class LidarBench:
    scans: int
    cameras: int
    width: int
    height: int
    points_per_scan: float
    seen_fraction: float
    read_ms_per_scan: float  # decoding and deskewing
    label_ms_per_scan: float  # projection, occlusion and fusion over every camera

    def to_json_dict(self) -> dict[str, object]:
        return asdict(self)


def run_lidar_bench(*, frames: int, width: int, height: int, cameras: int, work_dir: Path) -> LidarBench:
    work_dir.mkdir(parents=True, exist_ok=True)
    log = work_dir / "bench-lidar.mcap"
    options = SampleOptions(frames=frames, width=width, height=height, cameras=cameras, lidar=True)
    try:
        write_sample_bag(log, options, overwrite=True)
        views = [_view(f) for f in FrameReader(log, ReaderOptions(camera="all"))]
        start = time.perf_counter()
        scans = list(ScanReader(log, [LIDAR_TOPIC]))
        read_s = time.perf_counter() - start
    finally:
        log.unlink(missing_ok=True)
    label_s, points, seen = 0.0, 0, 0
    for scan in scans:
        nearest = [
            min((v for v in views if v.camera == c), key=lambda v: abs(v.stamp_ns - scan.stamp_ns))
            for c in sorted({v.camera for v in views})
        ]
        start = time.perf_counter()
        labels = label_points(scan.points_world_m, nearest)
        label_s += time.perf_counter() - start
        points += len(labels.label)
        seen += labels.seen
    n = max(len(scans), 1)
    return LidarBench(
        len(scans),
        cameras,
        width,
        height,
        points / n,
        seen / max(points, 1),
        1e3 * read_s / n,
        1e3 * label_s / n,
    )


def _view(frame: Frame) -> CameraView:
    assert frame.world_from_camera is not None, "the sample has poses"
    shape = frame.rgb.shape[:2]
    labels = np.ones(shape, np.uint8)
    return CameraView(
        frame.camera,
        frame.stamp_ns,
        labels,
        np.full(shape, 0.5, np.float32),
        frame.intrinsics,
        frame.world_from_camera,
        frame.depth_m,
    )


def format_lidar_bench(result: LidarBench) -> str:
    return "\n".join(
        [
            f"LiDAR labelling on the sample: {result.scans} scans of {result.points_per_scan:.0f} points, "
            f"{result.cameras} camera(s) at {result.width}x{result.height}",
            f"  read, decode, deskew: {result.read_ms_per_scan:.1f} ms per scan",
            f"  label (project, occlusion, fusion): {result.label_ms_per_scan:.1f} ms per scan",
            f"  points a camera sees: {100 * result.seen_fraction:.1f}%",
        ]
    )
