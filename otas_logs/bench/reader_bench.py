"""``otas-logs bench reader``: frame assembly against bare MCAP iteration plus image decoding.

A long log is made by cycling a few rendered sample views at the requested size with fresh stamps
and the drive's TF, so a multi-gigabyte log takes seconds to write. Each measurement runs in its
own process, so its peak RSS is its own.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from otas_logs.frames.reader import FrameReader
from otas_logs.ros import messages as msgs
from otas_logs.sample import SampleOptions, SampleRig
from otas_logs.sample.trajectory import OPTICAL_FRAME
from otas_logs.writers.atomic import atomic_output
from otas_logs.writers.mcap_ros2 import QOS_LATCHED, Ros2McapWriter

if TYPE_CHECKING:
    from otas_logs.geometry.transforms import RigidTransform

__all__ = ["BenchResult", "peak_rss_mb", "run_reader_bench", "write_bench_log"]

COLOR = "/camera/color/image_raw"
DEPTH = "/camera/aligned_depth_to_color/image_raw"


@dataclass(frozen=True)
class BenchResult:
    kind: str  # "baseline" or "reader"
    frames: int
    seconds: float
    file_mb: float
    peak_rss_mb: float

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.seconds

    @property
    def mb_per_s(self) -> float:
        return self.file_mb / self.seconds


def write_bench_log(
    path: Path,
    *,
    frames: int,
    width: int,
    height: int,
    compressed: bool,
    distinct: int = 4,
    rate_hz: float = 10.0,
) -> None:
    """Write a sample-bag-like log of ``frames`` frames made from ``distinct`` rendered views.

    The camera runs at ``rate_hz`` and TF at 50 Hz (a low rate: a long log whose images are sparse).
    The log is written atomically, so an interrupted run leaves no partial log to reuse.

    Args:
        path: The MCAP to write; it must not exist.
        frames: How many colour frames (each with depth and camera info).
        width: Width of the images, in pixels.
        height: Height of the images, in pixels.
        compressed: Write JPEG ``CompressedImage`` colour instead of raw ``Image``.
        distinct: How many different views are rendered and cycled.
        rate_hz: The camera's frame rate, in Hz.

    Raises:
        OutputExistsError: ``path`` exists.
        UsageError: ``path`` is a directory.
        OutputError: The system refuses the write (permissions, a full disk, a file-size limit).
    """
    import cv2  # noqa: PLC0415

    rig = SampleRig.build(SampleOptions(frames=frames, width=width, height=height, rate_hz=rate_hz))
    views = [rig.render(rig.color_stamp_ns(i), with_color=True) for i in range(distinct)]
    rgbs = []
    for v in views:
        assert v.rgb is not None, "rendered with_color"
        rgbs.append(v.rgb)
    color_topic = f"{COLOR}/compressed" if compressed else COLOR
    jpegs = [
        cv2.imencode(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes() for rgb in rgbs
    ]
    depths = [
        np.where(np.isfinite(v.depth_m) & (v.depth_m < 20), np.round(v.depth_m * 1000), 0).astype(np.uint16)
        for v in views
    ]
    # atomic: an interrupted run must not leave a partial log that the next run would reuse
    with atomic_output(path) as temporary, open(temporary, "wb") as stream:
        w = Ros2McapWriter(stream)
        w.add_topic("/tf_static", "tf2_msgs/msg/TFMessage", qos=QOS_LATCHED)
        w.add_topic("/tf", "tf2_msgs/msg/TFMessage")
        w.add_topic(color_topic, "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image")
        w.add_topic(DEPTH, "sensor_msgs/msg/Image")
        w.add_topic("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo")
        start = rig.odom_from_base.stamps_ns[0]
        statics = [(start, "base_link", "camera_link", rig.base_from_link)]
        statics.append((start, "camera_link", OPTICAL_FRAME, rig.link_from_optical))
        w.write("/tf_static", msgs.tf_message_msg(statics), log_time_ns=start)
        tf = iter(zip(rig.odom_from_base.stamps_ns, rig.odom_from_base.transforms, strict=True))
        pending_tf: tuple[int, RigidTransform] | None = next(tf)
        for i in range(frames):
            stamp = rig.color_stamp_ns(i)
            while pending_tf is not None and pending_tf[0] <= stamp + 100_000_000:
                w.write(
                    "/tf",
                    msgs.tf_message_msg([(pending_tf[0], "odom", "base_link", pending_tf[1])]),
                    log_time_ns=pending_tf[0] + 1_000_000,
                )
                pending_tf = next(tf, None)
            k = i % distinct
            if compressed:
                color = msgs.compressed_image_msg(
                    stamp, OPTICAL_FRAME, jpegs[k], "rgb8; jpeg compressed bgr8"
                )
            else:
                color = msgs.image_msg(stamp, OPTICAL_FRAME, rgbs[k], "rgb8")
            w.write(color_topic, color, log_time_ns=stamp + 15_000_000)
            w.write(
                "/camera/color/camera_info",
                msgs.camera_info_msg(stamp, OPTICAL_FRAME, rig.intrinsics),
                log_time_ns=stamp + 15_100_000,
            )
            w.write(
                DEPTH,
                msgs.image_msg(stamp - 3_000_000, OPTICAL_FRAME, depths[k], "16UC1"),
                log_time_ns=stamp + 16_000_000,
            )
        w.finish()


def _baseline(path: Path) -> int:
    """Bare iteration of the topics the reader reads (images, camera info, TF) with CDR decoding
    and pixel decoding, nothing else."""
    import cv2  # noqa: PLC0415
    from mcap.reader import make_reader  # noqa: PLC0415
    from mcap_ros2.decoder import DecoderFactory  # noqa: PLC0415

    frames = 0
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        topics = [COLOR, f"{COLOR}/compressed", DEPTH, "/camera/color/camera_info", "/tf", "/tf_static"]
        for _, channel, _, msg in reader.iter_decoded_messages(topics=topics):
            if channel.topic == DEPTH:
                values = np.frombuffer(msg.data, "<u2").reshape(msg.height, msg.width)
                depth_m = values.astype(np.float32) / 1000.0
                depth_m[values == 0] = np.nan
            elif channel.topic == COLOR:
                np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.width, 3).copy()
                frames += 1
            elif channel.topic.endswith("/compressed"):
                bgr = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
                assert bgr is not None, "the bench log's own JPEGs decode"
                bgr[..., ::-1].copy()
                frames += 1
    return frames


def _reader(path: Path) -> int:

    return sum(1 for _ in FrameReader(path))


def peak_rss_mb() -> float:
    """This process's peak resident memory. VmHWM, unlike ru_maxrss, is not inherited over fork."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    import resource  # noqa: PLC0415

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def measure(kind: str, path: str) -> dict[str, float]:
    """Run one measurement in this process (called in a fresh subprocess)."""
    began = time.perf_counter()
    frames = _baseline(Path(path)) if kind == "baseline" else _reader(Path(path))
    seconds = time.perf_counter() - began
    return {"frames": frames, "seconds": seconds, "peak_rss_mb": peak_rss_mb()}


def _measure_in_subprocess(kind: str, path: Path) -> BenchResult:
    code = (
        "import json\nfrom otas_logs.bench.reader_bench import measure\n"
        f"print(json.dumps(measure({kind!r}, {str(path)!r})))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    values = json.loads(out.strip().splitlines()[-1])
    return BenchResult(
        kind, int(values["frames"]), values["seconds"], path.stat().st_size / 1e6, values["peak_rss_mb"]
    )


def run_reader_bench(path: Path) -> tuple[BenchResult, BenchResult]:
    """Time bare MCAP iteration with image decoding, then :class:`FrameReader`, on one log.

    The page cache is warmed first so both read from memory alike; each runs in its own process.

    Args:
        path: The log to read.

    Returns:
        The baseline's result and the reader's, in that order.
    """
    with open(path, "rb") as stream:
        while stream.read(64 << 20):
            pass
    return _measure_in_subprocess("baseline", path), _measure_in_subprocess("reader", path)
