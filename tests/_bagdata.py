"""Decode a sample bag with mcap_ros2 alone, independently of otas_logs' own readers."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from otas_logs.geometry import CameraIntrinsics, RigidTransform
from otas_logs.geometry.series import TransformSeries


def stamp_ns(header: object) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


@dataclass
class BagData:
    scene: dict
    metadata: dict[str, dict[str, str]]
    intrinsics: CameraIntrinsics | None = None
    frame_ids: set[str] = field(default_factory=set)
    odom: list[tuple[int, RigidTransform]] = field(default_factory=list)
    static: dict[tuple[str, str], RigidTransform] = field(default_factory=dict)
    depth_mm: dict[int, np.ndarray] = field(default_factory=dict)
    semantic: dict[int, np.ndarray] = field(default_factory=dict)
    rgb: dict[int, np.ndarray] = field(default_factory=dict)
    log_times: dict[str, list[tuple[int, int]]] = field(default_factory=dict)  # topic -> (log, stamp)
    types: dict[str, str] = field(default_factory=dict)

    def series(self) -> TransformSeries:
        return TransformSeries.from_samples("odom", "base_link", self.odom)

    def world_from_camera(self, stamp: int) -> np.ndarray:
        pose = self.series().at(stamp)
        pose = pose.compose(self.static[("base_link", "camera_link")])
        return pose.compose(self.static[("camera_link", "camera_color_optical_frame")]).matrix()


def _transform(t: object) -> RigidTransform:
    tr, rot = t.transform.translation, t.transform.rotation
    return RigidTransform((tr.x, tr.y, tr.z), (rot.x, rot.y, rot.z, rot.w))


def read_bag(path: Path) -> BagData:
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        scene = json.loads(next(iter(reader.iter_attachments())).data)
        data = BagData(scene=scene, metadata={m.name: m.metadata for m in reader.iter_metadata()})
        for schema, channel, message, msg in reader.iter_decoded_messages():
            data.types[channel.topic] = schema.name
            _add(data, channel.topic, msg, message.log_time)
    return data


def _add(data: BagData, topic: str, msg: object, log_time: int) -> None:
    if topic in ("/tf", "/tf_static"):
        for t in msg.transforms:
            data.log_times.setdefault(topic, []).append((log_time, stamp_ns(t.header)))
            if topic == "/tf":
                data.odom.append((stamp_ns(t.header), _transform(t)))
            else:
                data.static[(t.header.frame_id, t.child_frame_id)] = _transform(t)
        return
    stamp = stamp_ns(msg.header)
    data.log_times.setdefault(topic, []).append((log_time, stamp))
    data.frame_ids.add(msg.header.frame_id)
    if topic.endswith("camera_info"):
        k = msg.k
        data.intrinsics = CameraIntrinsics(msg.width, msg.height, k[0], k[4], k[2], k[5])
    elif "depth" in topic:
        assert msg.encoding == "16UC1" and msg.step == msg.width * 2
        data.depth_mm[stamp] = np.frombuffer(msg.data, "<u2").reshape(msg.height, msg.width)
    elif topic == "/ground_truth/semantic":
        assert msg.encoding == "mono8"
        data.semantic[stamp] = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.width)
    elif topic.endswith("/compressed"):
        assert "jpeg" in msg.format
        data.rgb[stamp] = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    elif topic.startswith("/camera/color/image_raw"):
        assert msg.encoding == "rgb8" and msg.step == msg.width * 3
        data.rgb[stamp] = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.width, 3)


def copy_channels(summary: object, writer: object) -> dict[int, int]:
    """Register a read file's schemas and channels with a started mcap Writer: old id -> new id."""
    schema_ids = {
        sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()
    }
    return {
        cid: writer.register_channel(c.topic, c.message_encoding, schema_ids[c.schema_id])
        for cid, c in summary.channels.items()
    }


def interior(mask: np.ndarray, radius: int = 2) -> np.ndarray:
    """Pixels whose whole (2r+1)^2 neighbourhood is in ``mask`` (away from label edges)."""
    kernel = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    return cv2.erode(mask.astype(np.uint8), kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(
        bool
    )
