"""Logs as the Foxglove SDK and video-recording robots write them: ``foxglove.*`` schemas in
protobuf (``mcap_protobuf``'s writer with ``foxglove_schemas_protobuf``'s messages) and in JSON,
and colour as H.264 ``CompressedVideo`` (encoded with PyAV's libx264, no B-frames, one access
unit per message, as Foxglove asks), in protobuf and as ROS 2 ``foxglove_msgs/msg/CompressedVideo``.

Colour frame i is flat, its red value ``20 + 10 i``; depth is 2 m; the camera moves 0.5 m per
frame along x in ``world``.
"""

from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np

W, H = 64, 48
START_NS = 1_766_000_000 * 10**9
PERIOD_NS = 100_000_000
CAMERA = "camera_optical"


def red(i: int) -> int:
    return 20 + 10 * i


def colour(i: int) -> np.ndarray:
    pixels = np.zeros((H, W, 3), np.uint8)
    pixels[..., 0] = red(i)
    pixels[..., 1] = 60
    return pixels


def h264_packets(frames: int, *, gop: int = 5) -> list[tuple[bytes, bool]]:
    """(access unit, is keyframe) per frame, as a robot's hardware encoder would send them."""
    import av

    encoder = av.CodecContext.create("libx264", "w")
    encoder.width, encoder.height, encoder.pix_fmt, encoder.framerate = W, H, "yuv420p", 10
    encoder.options = {"bf": "0", "g": str(gop), "tune": "zerolatency", "crf": "10"}
    packets = []
    for i in range(frames):
        frame = av.VideoFrame.from_ndarray(colour(i), format="rgb24").reformat(format="yuv420p")
        frame.pts = i
        packets += [(bytes(p), p.is_keyframe) for p in encoder.encode(frame)]
    packets += [(bytes(p), p.is_keyframe) for p in encoder.encode(None)]
    assert len(packets) == frames
    return packets


def _timestamp(stamp_ns: int):
    from google.protobuf.timestamp_pb2 import Timestamp

    return Timestamp(seconds=stamp_ns // 10**9, nanos=stamp_ns % 10**9)


def write_protobuf_log(
    out: Path, *, frames: int = 6, video: bool = False, first: int = 0, video_format: str = "h264"
) -> Path:
    """A Foxglove SDK log: colour (RawImage, or H.264 video), depth, calibration, transforms.
    ``first``: the first video packet written (a recording that starts inside a group)."""
    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
    from foxglove_schemas_protobuf.CompressedVideo_pb2 import CompressedVideo
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
    from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
    from mcap_protobuf.writer import Writer

    packets = h264_packets(frames) if video else []
    k = [40.0, 0, (W - 1) / 2, 0, 40.0, (H - 1) / 2, 0, 0, 1]
    p = [40.0, 0, (W - 1) / 2, 0, 0, 40.0, (H - 1) / 2, 0, 0, 0, 1, 0]
    depth = np.full((H, W), 2000, "<u2").tobytes()
    with open(out, "wb") as stream:
        writer = Writer(stream)
        for i in range(-1, frames + 1):
            stamp = START_NS + i * PERIOD_NS
            moving = FrameTransform(
                timestamp=_timestamp(stamp), parent_frame_id="world", child_frame_id="base",
                translation=Vector3(x=0.5 * i), rotation=Quaternion(w=1.0),
            )  # fmt: skip
            writer.write_message("/transforms", FrameTransforms(transforms=[moving]), stamp, stamp)
            if i == -1:
                mount = FrameTransform(
                    timestamp=_timestamp(stamp), parent_frame_id="base", child_frame_id=CAMERA,
                    translation=Vector3(z=1.0), rotation=Quaternion(w=1.0),
                )  # fmt: skip
                writer.write_message("/tf_static", mount, stamp, stamp)
            if not 0 <= i < frames:
                continue
            log = stamp + 1_000_000
            if video:
                if i >= first:
                    data, _ = packets[i]
                    message = CompressedVideo(
                        timestamp=_timestamp(stamp), frame_id=CAMERA, data=data, format=video_format
                    )
                    writer.write_message("/camera/video", message, log, log)
            else:
                image = RawImage(
                    timestamp=_timestamp(stamp), frame_id=CAMERA, width=W, height=H, encoding="rgb8",
                    step=3 * W, data=colour(i).tobytes(),
                )  # fmt: skip
                writer.write_message("/camera/image", image, log, log)
            writer.write_message(
                "/camera/depth",
                RawImage(timestamp=_timestamp(stamp), frame_id=CAMERA, width=W, height=H,
                         encoding="16UC1", step=2 * W, data=depth),
                log + 1000, log + 1000,
            )  # fmt: skip
            calibration = CameraCalibration(
                timestamp=_timestamp(stamp), frame_id=CAMERA, width=W, height=H,
                distortion_model="plumb_bob", D=[0.0] * 5, K=k, R=[1, 0, 0, 0, 1, 0, 0, 0, 1], P=p,
            )  # fmt: skip
            writer.write_message("/camera/calibration", calibration, log + 2000, log + 2000)
        writer.finish()
    return out


_JSON_SCHEMAS = {  # the parts of Foxglove's JSON schemas these messages use
    "foxglove.RawImage": {"type": "object", "title": "foxglove.RawImage"},
    "foxglove.CameraCalibration": {"type": "object", "title": "foxglove.CameraCalibration"},
    "foxglove.FrameTransform": {"type": "object", "title": "foxglove.FrameTransform"},
}


def write_json_log(out: Path, *, frames: int = 4, k: list[float] | None = None) -> Path:
    """The same log in Foxglove's JSON encoding (bytes as base64, times as ``{sec, nsec}``)."""
    from mcap.writer import Writer

    with open(out, "wb") as stream:
        writer = Writer(stream)
        writer.start("", "test")
        channels = {}
        for topic, schema in (
            ("/camera/image", "foxglove.RawImage"),
            ("/camera/calibration", "foxglove.CameraCalibration"),
            ("/transforms", "foxglove.FrameTransform"),
        ):
            sid = writer.register_schema(schema, "jsonschema", json.dumps(_JSON_SCHEMAS[schema]).encode())
            channels[topic] = writer.register_channel(topic, "json", sid)

        def put(topic: str, log: int, body: dict) -> None:
            writer.add_message(channels[topic], log, json.dumps(body).encode(), log)

        for i in range(-1, frames + 1):
            stamp = START_NS + i * PERIOD_NS
            time = {"sec": stamp // 10**9, "nsec": stamp % 10**9}
            put("/transforms", stamp, {
                "timestamp": time, "parent_frame_id": "world", "child_frame_id": CAMERA,
                "translation": {"x": 0.5 * i, "y": 0, "z": 0}, "rotation": {"x": 0, "y": 0, "z": 0, "w": 1},
            })  # fmt: skip
            if not 0 <= i < frames:
                continue
            put("/camera/image", stamp + 1_000_000, {
                "timestamp": time, "frame_id": CAMERA, "width": W, "height": H, "encoding": "rgb8",
                "step": 3 * W, "data": base64.b64encode(colour(i).tobytes()).decode(),
            })  # fmt: skip
            put("/camera/calibration", stamp + 2_000_000, {
                "timestamp": time, "frame_id": CAMERA, "width": W, "height": H, "distortion_model": "",
                "D": [], "K": [40.0, 0, 31.5, 0, 40.0, 23.5, 0, 0, 1] if k is None else k, "R": [], "P": [],
            })  # fmt: skip
        writer.finish()
    return out


COMPRESSED_VIDEO_MSG = "builtin_interfaces/Time timestamp\nstring frame_id\nuint8[] data\nstring format\n"


def write_ros2_video_log(out: Path, *, frames: int = 12) -> Path:
    """A ROS 2 robot recording its camera as foxglove_msgs/msg/CompressedVideo (H.264)."""
    from mcap_ros2.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    from otas_logs.geometry.camera import CameraIntrinsics
    from otas_logs.geometry.transforms import RigidTransform
    from otas_logs.ros import messages as msgs

    store = get_typestore(Stores.ROS2_JAZZY)

    def definition(name: str) -> str:
        return store.generate_msgdef(name, ros_version=2)[0]

    packets = h264_packets(frames)
    intrinsics = CameraIntrinsics(W, H, 40.0, 40.0, (W - 1) / 2, (H - 1) / 2)
    with open(out, "wb") as stream:
        writer = Writer(stream)
        video = writer.register_msgdef("foxglove_msgs/msg/CompressedVideo", COMPRESSED_VIDEO_MSG)
        info = writer.register_msgdef("sensor_msgs/msg/CameraInfo", definition("sensor_msgs/msg/CameraInfo"))
        tf = writer.register_msgdef("tf2_msgs/msg/TFMessage", definition("tf2_msgs/msg/TFMessage"))
        for i in range(-1, frames + 1):
            stamp = START_NS + i * PERIOD_NS
            edge = [(stamp, "world", CAMERA, RigidTransform((0.5 * i, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)))]
            writer.write_message("/tf", tf, _ros_dict(msgs.tf_message_msg(edge)), stamp, stamp)
            if not 0 <= i < frames:
                continue
            sec, nsec = stamp // 10**9, stamp % 10**9
            body = {
                "timestamp": {"sec": sec, "nanosec": nsec},
                "frame_id": CAMERA,
                "data": packets[i][0],
                "format": "h264",
            }
            writer.write_message("/camera/color/video", video, body, stamp + 1_000_000, stamp + 1_000_000)
            writer.write_message(
                "/camera/color/camera_info",
                info,
                _ros_dict(msgs.camera_info_msg(stamp, CAMERA, intrinsics)),
                stamp + 2_000_000,
                stamp + 2_000_000,
            )
        writer.finish()
    return out


def _ros_dict(msg) -> object:
    """A rosbags message as the nested dicts mcap_ros2's writer takes."""
    if hasattr(msg, "__dataclass_fields__"):
        return {f: _ros_dict(getattr(msg, f)) for f in msg.__dataclass_fields__ if f != "__msgtype__"}
    if isinstance(msg, list):
        return [_ros_dict(m) for m in msg]
    if isinstance(msg, np.ndarray):
        return msg.tolist() if msg.dtype != np.uint8 else msg.tobytes()
    return msg
