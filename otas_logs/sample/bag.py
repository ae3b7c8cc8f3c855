"""``otas-logs sample``: write the procedurally rendered drive as a ROS 2 MCAP recording.

Messages are produced lazily in log-time order (images are rendered when their turn comes), so
memory stays flat however many frames are asked for. ``cameras=2`` adds a second camera
(``sample.cameras``) with its own colour, depth, camera info and ground truth.
"""

from __future__ import annotations

import heapq
import json
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from otas_logs import __version__
from otas_logs.errors import UsageError
from otas_logs.geometry.camera import CameraIntrinsics
from otas_logs.geometry.series import TransformSeries
from otas_logs.geometry.transforms import RigidTransform, quat_to_matrix
from otas_logs.ros import messages as msgs
from otas_logs.sample import topics as T
from otas_logs.sample.cameras import MAX_CAMERAS, SampleCamera, sample_cameras
from otas_logs.sample.exact import transform
from otas_logs.sample.lidar import LIDAR_FRAME, LIDAR_TOPIC, TRUTH_TOPIC, LidarScan, SampleLidar
from otas_logs.sample.render import RenderedView, render_view
from otas_logs.sample.scene import SEMANTIC_CLASSES, Scene, build_scene
from otas_logs.sample.trajectory import (
    BASE_FRAME,
    OPTICAL_FRAME,
    WORLD_FRAME,
    Drive,
)
from otas_logs.writers.atomic import atomic_output
from otas_logs.writers.mcap_ros2 import QOS_LATCHED, Ros2McapWriter

__all__ = ["SampleOptions", "SampleReport", "SampleRig", "write_sample_bag"]


@dataclass(frozen=True)
class SampleOptions:
    """What the sample recording holds and how it is rendered.

    Attributes:
        frames: Colour frames per camera (each with depth, camera info and ground truth).
        width: Image width, in pixels.
        height: Image height, in pixels.
        compressed: JPEG ``CompressedImage`` colour instead of raw ``Image``.
        seed: Seed of the scene, the sensor noise and the transport latencies.
        rate_hz: Camera frame rate, in Hz.
        tf_rate_hz: Rate of the published TF and odometry, in Hz.
        max_depth_m: Depth beyond this (in metres) is written as 0, invalid.
        speed_mps: Driving speed, in m/s.
        cameras: Number of cameras, 1 to ``MAX_CAMERAS`` (2: also ``/camera_left``); any other
            number is a ``UsageError``.
        lidar: Also a spinning LiDAR with per-point ground truth.
    """

    frames: int = 60
    width: int = 640
    height: int = 480
    compressed: bool = False
    seed: int = 0
    rate_hz: float = 10.0
    tf_rate_hz: float = 50.0
    max_depth_m: float = 20.0
    speed_mps: float = 1.5
    cameras: int = 1  # 2: also /camera_left (sample.cameras)
    lidar: bool = False  # also a spinning LiDAR (sample.lidar) with per-point ground truth

    def __post_init__(self) -> None:
        if not 1 <= self.cameras <= MAX_CAMERAS:
            raise UsageError(f"`cameras` {self.cameras}: the sample has 1 to {MAX_CAMERAS} cameras")


@dataclass(frozen=True)
class SampleReport:
    path: Path
    frames: int
    messages: int
    start_ns: int
    end_ns: int


def sample_intrinsics(width: int, height: int) -> CameraIntrinsics:
    """A 70 degree horizontal field of view with the principal point slightly off centre."""
    fx = width / (2.0 * np.tan(np.deg2rad(35.0)))
    return CameraIntrinsics(
        width, height, fx, fx, (width - 1) / 2 + 0.005 * width, (height - 1) / 2 - 0.005 * height
    )


@dataclass(frozen=True)
class SampleRig:
    """Everything that fixes the recording's geometry: the scene, camera, clock and published TF."""

    options: SampleOptions
    scene: Scene
    intrinsics: CameraIntrinsics
    drive: Drive
    odom_from_base: TransformSeries
    base_from_link: RigidTransform
    link_from_optical: RigidTransform
    cameras: tuple[SampleCamera, ...] = ()  # the first is the one base_from_link mounts
    lidar: SampleLidar | None = None

    @classmethod
    def build(cls, options: SampleOptions) -> SampleRig:
        duration_s = options.frames / options.rate_hz + 0.2
        road_end = options.speed_mps * duration_s
        scene = build_scene(options.seed, 0.0, road_end)
        drive = Drive(scene.road, speed_mps=options.speed_mps)
        last_ns = T.START_NS + T.FIRST_FRAME_OFFSET_NS + round(options.frames * 1e9 / options.rate_hz)
        series = drive.sample(T.START_NS, last_ns + 100_000_000, options.tf_rate_hz)
        cameras = sample_cameras(options.cameras)
        intrinsics = sample_intrinsics(options.width, options.height)
        front = cameras[0]
        lidar = SampleLidar() if options.lidar else None
        return cls(
            options,
            scene,
            intrinsics,
            drive,
            series,
            front.base_from_link,
            front.link_from_optical,
            cameras,
            lidar,
        )

    def color_stamp_ns(self, index: int) -> int:
        return T.START_NS + T.FIRST_FRAME_OFFSET_NS + round(index * 1e9 / self.options.rate_hz)

    def depth_stamp_ns(self, index: int) -> int:
        jitter = int(np.random.default_rng([self.options.seed, index, 1]).integers(-400_000, 400_000))
        return self.color_stamp_ns(index) + T.DEPTH_OFFSET_NS + jitter

    def scan_stamps_ns(self) -> list[int]:
        """The LiDAR's revolutions: 23 ms after the first frame, every period, while the TF lasts
        (each ends before the last frame's TF); none without a LiDAR."""
        if self.lidar is None:
            return []
        first, period = self.color_stamp_ns(0) + T.LIDAR_OFFSET_NS, self.lidar.period_ns
        count = max((self.color_stamp_ns(self.options.frames - 1) - first) // period + 1, 1)
        return [first + k * period for k in range(count)]

    def scan(self, index: int) -> LidarScan:
        assert self.lidar is not None, "scans are asked for only with a LiDAR"
        stamp = self.scan_stamps_ns()[index]
        return self.lidar.scan(self.scene, self.odom_from_base, stamp, self.options.seed)

    def world_from_camera(self, stamp_ns: int, camera: int = 0) -> np.ndarray:
        """``odom <- optical`` of ``camera`` at a stamp, interpolated from the published TF (4x4)."""
        mount = self.cameras[camera] if self.cameras else None
        base_from_link = mount.base_from_link if mount else self.base_from_link
        link_from_optical = mount.link_from_optical if mount else self.link_from_optical
        pose = self.odom_from_base.at(stamp_ns).compose(base_from_link).compose(link_from_optical)
        return pose.matrix()

    def render(
        self, stamp_ns: int, *, with_color: bool, noise_seed: int | None = None, camera: int = 0
    ) -> RenderedView:
        return render_view(
            self.scene,
            self.world_from_camera(stamp_ns, camera),
            self.intrinsics,
            with_color=with_color,
            sensor_noise_seed=noise_seed,
        )


def write_sample_bag(
    path: str | Path,
    options: SampleOptions,
    *,
    overwrite: bool = False,
    on_frame: Callable[[int], None] | None = None,
) -> SampleReport:
    """Render and write the sample recording to ``path`` (atomically).

    Args:
        path: The MCAP to write.
        options: What the recording holds.
        overwrite: Replace ``path`` if it exists.
        on_frame: Called with each frame's index once the first camera's colour image is written.

    Returns:
        The path, the frames, the number of messages and the first and last log times (ns).

    Raises:
        OutputExistsError: ``path`` exists and ``overwrite`` is False.
        UsageError: ``path`` is a directory.
        OutputError: The system refuses the write (permissions, a full disk, a file-size limit).
        RuntimeError: OpenCV fails to encode a JPEG frame (``compressed``).
    """
    rig = SampleRig.build(options)
    count, first, last = 0, None, 0
    with atomic_output(path, overwrite=overwrite) as tmp, open(tmp, "wb") as stream:
        writer = Ros2McapWriter(stream)
        _declare_topics(writer, rig.cameras, compressed=options.compressed, lidar=options.lidar)
        for log_ns, topic, message in _messages(rig, on_frame):
            writer.write(topic, message, log_time_ns=log_ns)
            count += 1
            first = log_ns if first is None else first
            last = log_ns
        _write_ground_truth(writer, rig, first or T.START_NS)
        writer.finish()
    return SampleReport(Path(path), options.frames, count, first or 0, last)


def _declare_topics(
    writer: Ros2McapWriter, cameras: tuple[SampleCamera, ...], *, compressed: bool, lidar: bool
) -> None:
    image_type = "sensor_msgs/msg/Image"
    writer.add_topic(T.TF_STATIC_TOPIC, "tf2_msgs/msg/TFMessage", qos=QOS_LATCHED)
    writer.add_topic(T.TF_TOPIC, "tf2_msgs/msg/TFMessage")
    writer.add_topic(T.ODOM_TOPIC, "nav_msgs/msg/Odometry")
    for c in cameras:
        color = c.color_compressed_topic if compressed else c.color_topic
        writer.add_topic(color, "sensor_msgs/msg/CompressedImage" if compressed else image_type)
        writer.add_topic(c.depth_topic, image_type)
        writer.add_topic(c.camera_info_topic, "sensor_msgs/msg/CameraInfo")
        writer.add_topic(c.semantic_topic, image_type)
    if lidar:
        writer.add_topic(LIDAR_TOPIC, "sensor_msgs/msg/PointCloud2")
        writer.add_topic(TRUTH_TOPIC, "sensor_msgs/msg/PointCloud2")


Event = tuple[int, int, str, int, int]  # (log_time_ns, tie-break order, kind, index, camera)


def _schedule(rig: SampleRig) -> list[Event]:
    """Every message's log time: header stamp plus a seeded transport latency (the first camera's
    draws as ever: a second camera's come from a generator of its own)."""
    rng = np.random.default_rng([rig.options.seed, 7])
    events: list[Event] = [(T.START_NS + 200_000, 0, "tf_static", 0, 0)]
    for i, stamp in enumerate(rig.odom_from_base.stamps_ns):
        events.append((stamp + int(rng.integers(400_000, 2_000_000)), 1, "tf", i, 0))
        events.append((stamp + int(rng.integers(600_000, 2_500_000)), 2, "odom", i, 0))
    for c in range(len(rig.cameras)):
        draws = rng if c == 0 else np.random.default_rng([rig.options.seed, 7, c])
        for i in range(rig.options.frames):
            color_log = rig.color_stamp_ns(i) + int(draws.integers(12_000_000, 20_000_000))
            events.append((color_log, 3, "color", i, c))
            events.append((color_log + 150_000, 4, "info", i, c))
            events.append((color_log + 300_000, 5, "semantic", i, c))
            depth_log = rig.depth_stamp_ns(i) + int(draws.integers(10_000_000, 18_000_000))
            events.append((depth_log, 6, "depth", i, c))
    lidar_draws = np.random.default_rng([rig.options.seed, 7, 99])  # the cameras' draws unchanged
    for k, stamp in enumerate(rig.scan_stamps_ns()):
        # published when the revolution is complete, as the driver does
        scan_log = stamp + rig.lidar.period_ns + int(lidar_draws.integers(2_000_000, 6_000_000))  # type: ignore[union-attr]
        events.append((scan_log, 7, "scan", k, 0))
        events.append((scan_log + 100_000, 8, "scan_truth", k, 0))
    heapq.heapify(events)
    return [heapq.heappop(events) for _ in range(len(events))]


def _messages(rig: SampleRig, on_frame: Callable[[int], None] | None) -> Iterator[tuple[int, str, object]]:
    color_views: dict[tuple[int, int], RenderedView] = {}  # rendered once, for colour and semantic
    scans: dict[int, LidarScan] = {}  # cast once, for the scan and its ground truth
    for log_ns, _, kind, i, c in _schedule(rig):
        camera = rig.cameras[c]
        if kind in ("scan", "scan_truth"):
            scan = scans.setdefault(i, rig.scan(i)) if kind == "scan" else scans.pop(i)
            yield log_ns, *_scan_messages(scan, truth=kind == "scan_truth")
        elif kind == "tf_static":
            yield log_ns, T.TF_STATIC_TOPIC, _tf_static(rig)
        elif kind == "tf":
            stamp = rig.odom_from_base.stamps_ns[i]
            tf = (stamp, WORLD_FRAME, BASE_FRAME, rig.odom_from_base.transforms[i])
            yield log_ns, T.TF_TOPIC, msgs.tf_message_msg([tf])
        elif kind == "odom":
            yield log_ns, T.ODOM_TOPIC, _odometry(rig, i)
        elif kind == "info":
            stamp = rig.color_stamp_ns(i)
            yield (
                log_ns,
                camera.camera_info_topic,
                msgs.camera_info_msg(stamp, camera.optical_frame, rig.intrinsics),
            )
        elif kind == "depth":
            yield log_ns, camera.depth_topic, _depth(rig, i, c)
        else:
            if (c, i) not in color_views:
                noise = rig.options.seed * 100_003 + i + c * 1_000_003
                color_views[c, i] = rig.render(
                    rig.color_stamp_ns(i), with_color=True, noise_seed=noise, camera=c
                )
            view = color_views[c, i] if kind == "color" else color_views.pop((c, i))
            if kind == "color":
                yield log_ns, *_color(rig, i, view, camera)
                if on_frame is not None and c == 0:
                    on_frame(i)
            else:
                labels = msgs.image_msg(rig.color_stamp_ns(i), camera.optical_frame, view.class_id, "mono8")
                yield log_ns, camera.semantic_topic, labels


def _tf_static(rig: SampleRig) -> object:
    lidar = [(T.START_NS, BASE_FRAME, LIDAR_FRAME, rig.lidar.base_from_lidar)] if rig.lidar else []
    return msgs.tf_message_msg(
        [
            entry
            for c in rig.cameras
            for entry in (
                (T.START_NS, BASE_FRAME, c.link_frame, c.base_from_link),
                (T.START_NS, c.link_frame, c.optical_frame, c.link_from_optical),
            )
        ]
        + lidar
    )


# the ROS 2 velodyne_pointcloud driver's XYZIRT layout: packed, 22 bytes a point
_VELODYNE = np.dtype(
    {"names": ["x", "y", "z", "intensity", "ring", "time"],
     "formats": ["<f4", "<f4", "<f4", "<f4", "<u2", "<f4"], "offsets": [0, 4, 8, 12, 16, 18], "itemsize": 22}
)  # fmt: skip
_TRUTH = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("label", "<u4")])


def _scan_messages(scan: LidarScan, *, truth: bool) -> tuple[str, object]:
    """The scan as the driver publishes it, or its ground truth: the same points with their class."""
    cloud = np.zeros(len(scan.xyz_m), dtype=_TRUTH if truth else _VELODYNE)
    cloud["x"], cloud["y"], cloud["z"] = scan.xyz_m.T
    if truth:
        cloud["label"] = scan.class_id
    else:
        cloud["intensity"], cloud["ring"], cloud["time"] = scan.intensity, scan.ring, scan.time_s
    return (TRUTH_TOPIC if truth else LIDAR_TOPIC), msgs.point_cloud_msg(cloud, scan.stamp_ns, LIDAR_FRAME)


def _color(rig: SampleRig, i: int, view: RenderedView, camera: SampleCamera) -> tuple[str, object]:
    stamp, rgb, frame = rig.color_stamp_ns(i), view.rgb, camera.optical_frame
    assert rgb is not None, "colour frames are rendered with_color"
    if not rig.options.compressed:
        return camera.color_topic, msgs.image_msg(stamp, frame, rgb, "rgb8")
    import cv2  # noqa: PLC0415 - only the compressed variant needs OpenCV

    ok, jpeg = cv2.imencode(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 90])
    if not ok:
        raise RuntimeError("OpenCV failed to encode a JPEG frame")
    message = msgs.compressed_image_msg(stamp, frame, jpeg.tobytes(), T.JPEG_FORMAT)
    return camera.color_compressed_topic, message


def _depth(rig: SampleRig, i: int, camera: int) -> object:
    stamp = rig.depth_stamp_ns(i)
    depth_m = rig.render(stamp, with_color=False, camera=camera).depth_m
    valid = np.isfinite(depth_m) & (depth_m <= rig.options.max_depth_m)
    depth_mm = np.where(valid, np.round(np.where(valid, depth_m, 0.0) * 1000.0), 0).astype(np.uint16)
    return msgs.image_msg(stamp, rig.cameras[camera].optical_frame, depth_mm, "16UC1")


def _odometry(rig: SampleRig, i: int) -> object:
    """Pose from the TF sample; twist in ``base_link`` by central differences of the drive."""
    stamp = rig.odom_from_base.stamps_ns[i]
    pose = rig.odom_from_base.transforms[i]
    t_s, h = (stamp - T.START_NS) / 1e9, 1e-3
    before, after = rig.drive.odom_from_base(t_s - h), rig.drive.odom_from_base(t_s + h)
    rotation = quat_to_matrix(np.asarray(pose.rotation_xyzw))
    velocity = (np.asarray(after.translation_m) - np.asarray(before.translation_m)) / (2 * h)
    # after @ before.T, and the products below, in one summation order on every CPU: the sample's
    # bytes are test data (exact.py)
    rot_after, rot_before = (quat_to_matrix(np.asarray(p.rotation_xyzw)) for p in (after, before))
    delta = transform(rot_after, rot_before)
    omega_world = np.array(
        [delta[2, 1] - delta[1, 2], delta[0, 2] - delta[2, 0], delta[1, 0] - delta[0, 1]]
    ) / (4 * h)
    return msgs.odometry_msg(
        stamp,
        WORLD_FRAME,
        BASE_FRAME,
        pose=pose,
        linear_mps=transform(velocity, rotation.T),
        angular_radps=transform(omega_world, rotation.T),
    )


def _write_ground_truth(writer: Ros2McapWriter, rig: SampleRig, log_ns: int) -> None:
    writer.add_metadata("semantic_classes", {str(c.class_id): c.name for c in SEMANTIC_CLASSES})
    writer.add_metadata(
        "otas_sample",
        {
            "generator": "otas-logs sample",
            "version": __version__,
            "world_frame": WORLD_FRAME,
            "camera_frame": OPTICAL_FRAME,
            "semantic_topic": T.SEMANTIC_TOPIC,
            **(
                {"semantic_topics": json.dumps({c.namespace: c.semantic_topic for c in rig.cameras})}
                if len(rig.cameras) > 1
                else {}
            ),
            "depth_encoding": "16UC1 millimetres, 0 = invalid",
            **({"lidar_topic": LIDAR_TOPIC, "lidar_truth_topic": TRUTH_TOPIC} if rig.lidar else {}),
            **{k: json.dumps(v) for k, v in asdict(rig.options).items()},
        },
    )
    scene = json.dumps(rig.scene.to_json_dict(), indent=1).encode()
    writer.add_attachment("ground_truth/scene.json", "application/json", scene, log_time_ns=log_ns)
