"""Decoding ROS image messages (and image files: ``features``) into numpy arrays.

Colour comes out as RGB uint8 (H, W, 3); depth as float32 metres (H, W) with NaN where invalid.
Works on messages decoded by either mcap_ros2 (``data`` as bytes) or rosbags (numpy arrays).
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any

import numpy as np

from otas_logs.errors import ImageSizeError, InputLogError, InputNotFoundError, SchemaError
from otas_logs.sources.rvl import decode_rvl

__all__ = [
    "COLOUR_ENCODINGS",
    "GREY_ENCODINGS",
    "MAX_IMAGE_PIXELS",
    "compressed_size",
    "compressed_to_depth_m",
    "compressed_to_rgb",
    "image_to_depth_m",
    "image_to_rgb",
    "read_rgb_image",
]

# The most pixels a compressed image may declare (an 8K frame has 33 M). A tiny PNG can declare
# 30000x30000, which OpenCV would decode into gigabytes; its own limit is 2^30 pixels.
MAX_IMAGE_PIXELS = 1 << 26

# ROS Bayer names vs OpenCV's (cv_bridge's mapping: OpenCV names the pattern from the second row)
_BAYER = {
    "bayer_rggb8": "COLOR_BayerBG2RGB",
    "bayer_bggr8": "COLOR_BayerRG2RGB",
    "bayer_gbrg8": "COLOR_BayerGR2RGB",
    "bayer_grbg8": "COLOR_BayerGB2RGB",
}
_YUV = {"uyvy": "COLOR_YUV2RGB_UYVY", "yuv422": "COLOR_YUV2RGB_UYVY", "yuyv": "COLOR_YUV2RGB_YUYV"}
_YUV["yuv422_yuy2"] = _YUV["yuyv"]
_COLOR_LAYOUT = {  # encoding -> (channels, OpenCV conversion to RGB or None for a plain copy)
    "rgb8": (3, None),
    "bgr8": (3, "COLOR_BGR2RGB"),
    "8UC3": (3, "COLOR_BGR2RGB"),  # cv_bridge treats 8UC3 as BGR
    "rgba8": (4, "COLOR_RGBA2RGB"),
    "bgra8": (4, "COLOR_BGRA2RGB"),
}
# 16 bits per channel: the top 8 kept, as for mono16 (cv_bridge scales 16 to 8 bits the same way)
_COLOR_LAYOUT_16 = {"rgb16": "rgb8", "bgr16": "bgr8", "rgba16": "rgba8", "bgra16": "bgra8"}
_DEPTH_DTYPE = {"16UC1": "u2", "mono16": "u2", "32FC1": "f4"}
GREY_ENCODINGS = frozenset({"mono8", "8UC1"})
# what image_to_rgb decodes as colour (mono16 and 16UC1 too, but those are depth to the pairing)
COLOUR_ENCODINGS = frozenset({*_COLOR_LAYOUT, *_COLOR_LAYOUT_16, *_BAYER, *_YUV}) | GREY_ENCODINGS


def _raw(data: Any) -> np.ndarray:
    if isinstance(data, np.ndarray):
        return data.view(np.uint8).reshape(-1)
    return np.frombuffer(data, dtype=np.uint8)


def _rows(msg: Any, bytes_per_pixel: int, what: str) -> np.ndarray:
    """The pixel bytes (H, W * bpp), dropping any ``step`` padding at the end of each row."""
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    row_bytes = width * bytes_per_pixel
    data = _raw(msg.data)
    if step < row_bytes or data.size < step * height:
        raise SchemaError(
            f"{what} {msg.encoding!r} image {width}x{height}: step {step} and {data.size} data bytes "
            f"do not hold {row_bytes} bytes per row"
        )
    return data[: step * height].reshape(height, step)[:, :row_bytes]


def image_to_rgb(msg: Any) -> np.ndarray:
    """An RGB uint8 (H, W, 3) array from a ``sensor_msgs/Image``."""
    encoding = str(msg.encoding)
    if encoding in _COLOR_LAYOUT or encoding in _COLOR_LAYOUT_16:
        return _packed_rgb(msg, encoding)
    if encoding in ("mono8", "8UC1"):
        gray = _rows(msg, 1, "colour")
        return np.repeat(gray[..., None], 3, axis=2)
    if encoding in ("mono16", "16UC1"):
        values = _rows(msg, 2, "colour").view(">u2" if msg.is_bigendian else "<u2")
        gray = (values >> 8).astype(np.uint8)
        return np.repeat(gray[..., None], 3, axis=2)
    import cv2  # noqa: PLC0415 - only these encodings need OpenCV

    if encoding in _BAYER:
        mosaic = np.ascontiguousarray(_rows(msg, 1, "colour"))
        return _cv(lambda: cv2.cvtColor(mosaic, getattr(cv2, _BAYER[encoding])), encoding)
    if encoding in _YUV:
        if int(msg.width) % 2:  # two pixels share one chroma pair
            raise SchemaError(f"{encoding!r} image {msg.width}x{msg.height}: the width must be even")
        packed = np.ascontiguousarray(_rows(msg, 2, "colour")).reshape(int(msg.height), int(msg.width), 2)
        return _cv(lambda: cv2.cvtColor(packed, getattr(cv2, _YUV[encoding])), encoding)
    raise SchemaError(f"unsupported colour image encoding {encoding!r}")


def _packed_rgb(msg: Any, encoding: str) -> np.ndarray:
    """RGB from interleaved 8- or 16-bit channels (of 16, the top 8 bits)."""
    wide = encoding in _COLOR_LAYOUT_16
    channels, conversion = _COLOR_LAYOUT[_COLOR_LAYOUT_16.get(encoding, encoding)]
    shape = (int(msg.height), int(msg.width), channels)
    if wide:
        values = _rows(msg, 2 * channels, "colour").view(">u2" if msg.is_bigendian else "<u2")
        pixels = (values >> 8).astype(np.uint8).reshape(shape)
    else:
        pixels = _rows(msg, channels, "colour").reshape(shape)
    if conversion is None:
        return pixels if wide else pixels.copy()
    import cv2  # noqa: PLC0415

    # OpenCV swaps channels ~50x faster than numpy's reversed-stride copy
    return cv2.cvtColor(np.ascontiguousarray(pixels), getattr(cv2, conversion))


def _invalid_to_nan(depth_m: np.ndarray, max_depth_m: float | None) -> np.ndarray:
    """NaN where depth is not finite, not positive or beyond the range (in place, float32)."""
    with np.errstate(invalid="ignore"):
        bad = ~(depth_m > 0)  # also true for NaN
        if max_depth_m is not None:
            bad |= depth_m > max_depth_m
        else:
            bad |= depth_m == np.inf
    depth_m[bad] = np.nan
    return depth_m


def image_to_depth_m(msg: Any, *, max_depth_m: float | None = None) -> np.ndarray:
    """Depth in metres (H, W) float32 from a 16UC1/mono16 (mm) or 32FC1 (m) ``sensor_msgs/Image``."""
    encoding = str(msg.encoding)
    if encoding not in _DEPTH_DTYPE:
        raise SchemaError(f"unsupported depth image encoding {encoding!r} (expected 16UC1, mono16 or 32FC1)")
    code = _DEPTH_DTYPE[encoding]
    dtype = np.dtype((">" if msg.is_bigendian else "<") + code)
    values = _rows(msg, dtype.itemsize, "depth").view(dtype).reshape(int(msg.height), int(msg.width))
    if code == "u2":  # millimetres: one pass to metres, and 0 (the only invalid value) to NaN
        depth_m = np.divide(values, np.float32(1000.0), dtype=np.float32)  # correctly rounded
        depth_m[values == 0] = np.nan
        if max_depth_m is not None:
            depth_m[depth_m > max_depth_m] = np.nan
        return depth_m
    return _invalid_to_nan(values.astype(np.float32), max_depth_m)


def compressed_to_rgb(msg: Any, *, expected_size: tuple[int, int] | None = None) -> np.ndarray:
    """RGB uint8 (H, W, 3) from a jpeg or png ``sensor_msgs/CompressedImage``.

    ``expected_size`` (width, height), from the camera info: a png or jpeg whose header declares
    another size raises :class:`ImageSizeError` before anything is decoded, as does one beyond
    :data:`MAX_IMAGE_PIXELS`."""
    import cv2  # noqa: PLC0415

    fmt = str(msg.format).lower()
    if "compresseddepth" in fmt:
        raise SchemaError(f"CompressedImage format {msg.format!r} is depth, not colour")
    data = _raw(msg.data)
    _check_size(data, msg.format, expected_size)
    bgr = _cv(lambda: cv2.imdecode(data, cv2.IMREAD_COLOR), msg.format)
    if bgr is None:
        raise SchemaError(f"CompressedImage with format {msg.format!r}: data is not a decodable jpeg or png")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)  # not bgr[..., ::-1]: that copy costs ~2 ms at VGA


_COMPRESSED_DEPTH_HEADER = struct.Struct("<iff")  # compression format, depthQuantA, depthQuantB


def compressed_to_depth_m(msg: Any, *, max_depth_m: float | None = None) -> np.ndarray:
    """Depth in metres from image_transport's ``compressedDepth`` (12-byte header, then a PNG).

    16UC1 data is millimetres stored directly; 32FC1 data is stored as quantised inverse depth,
    ``depth = quant_a / (value - quant_b)`` with 0 meaning invalid.
    """
    import cv2  # noqa: PLC0415

    fmt = str(msg.format)
    if "compresseddepth" not in fmt.lower():
        raise SchemaError(f"CompressedImage format {fmt!r} is not compressedDepth")
    raw = _raw(msg.data)
    if raw.size <= _COMPRESSED_DEPTH_HEADER.size:
        raise SchemaError(f"compressedDepth message of {raw.size} bytes is too short")
    _, quant_a, quant_b = _COMPRESSED_DEPTH_HEADER.unpack(raw[: _COMPRESSED_DEPTH_HEADER.size].tobytes())
    payload = raw[_COMPRESSED_DEPTH_HEADER.size :]
    if fmt.lower().rstrip().endswith("rvl"):
        values = _rvl_values(payload, fmt)
    else:
        _check_size(payload, fmt, None)
        values = _cv(lambda: cv2.imdecode(payload, cv2.IMREAD_UNCHANGED), fmt)
        if values is None or values.dtype != np.uint16 or values.ndim != 2:
            raise SchemaError(f"compressedDepth ({fmt!r}): payload is not a 16-bit single-channel PNG")
    if fmt.split(";", maxsplit=1)[0].strip() == "32FC1":
        with np.errstate(divide="ignore"):
            depth_m = np.where(values > 0, quant_a / (values.astype(np.float32) - quant_b), np.nan)
    else:
        depth_m = values.astype(np.float32) / np.float32(1000.0)
    return _invalid_to_nan(depth_m.astype(np.float32), max_depth_m)


def _rvl_values(payload: np.ndarray, fmt: str) -> np.ndarray:
    """The 16-bit values of an RVL payload: width and height (uint32 each), then the RVL stream."""

    if payload.size < 8:
        raise SchemaError(f"compressedDepth ({fmt!r}): {payload.size} bytes, too short for its size")
    width, height = struct.unpack("<II", payload[:8].tobytes())
    # as image_transport checks: RVL never compresses 2-byte pixels 100 times
    if not width or not height or width * height > min(MAX_IMAGE_PIXELS, 50 * payload.size):
        raise ImageSizeError(
            "image too large" if width * height > MAX_IMAGE_PIXELS else "undecodable size",
            f"compressedDepth ({fmt!r}) declares {width}x{height} pixels in {payload.size} bytes "
            "(not decoded)",
        )
    return decode_rvl(payload[8:].tobytes(), width * height).reshape(height, width)


def _cv(call: Any, what: str) -> Any:
    """An OpenCV call whose error (several lines, with a source path) becomes a one-line SchemaError."""
    import cv2  # noqa: PLC0415

    try:
        return call()
    except cv2.error as err:
        raise SchemaError(f"{what!r} image: OpenCV cannot convert it ({err.err})") from err


def _check_size(data: np.ndarray, fmt: str, expected_size: tuple[int, int] | None) -> None:
    if data.size == 0:
        raise SchemaError(f"CompressedImage with format {fmt!r} has no data")
    size = compressed_size(data.tobytes())  # compressed: small next to what decoding allocates
    if size is None:
        return  # another codec, or a header OpenCV will reject on its own
    width, height = size
    if width * height > MAX_IMAGE_PIXELS:
        raise ImageSizeError(
            "image too large",
            f"CompressedImage ({fmt!r}) declares {width}x{height} pixels, more than the limit of "
            f"{MAX_IMAGE_PIXELS} (not decoded)",
        )
    if expected_size is not None and (width, height) != tuple(expected_size):
        raise ImageSizeError(
            "image size differs from camera info",
            f"{width}x{height} vs {expected_size[0]}x{expected_size[1]}",
        )


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
# JPEG start-of-frame markers (baseline, progressive, lossless, arithmetic); C4, C8, CC are not frames
_JPEG_SOF = frozenset({0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF})


def compressed_size(head: bytes) -> tuple[int, int] | None:
    """(width, height) from a png's IHDR or a jpeg's start-of-frame segment, read from the first
    bytes of the data; None for other data or when the header is not found there."""
    if head.startswith(_PNG_SIGNATURE) and head[12:16] == b"IHDR" and len(head) >= 24:
        width, height = struct.unpack_from(">II", head, 16)
        return width, height
    if head.startswith(b"\xff\xd8"):
        return _jpeg_size(head)
    return None


def _jpeg_size(head: bytes) -> tuple[int, int] | None:
    pos = 2
    while pos + 4 <= len(head):
        if head[pos] != 0xFF:
            return None
        marker = head[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker in (0x01, *range(0xD0, 0xD8)):  # markers without a length
            pos += 2
            continue
        (length,) = struct.unpack_from(">H", head, pos + 2)
        if marker in _JPEG_SOF:
            if pos + 9 > len(head):
                return None
            height, width = struct.unpack_from(">HH", head, pos + 5)
            return (width, height) if height else None  # 0: the height comes later, in a DNL segment
        if marker == 0xDA:  # start of scan before any frame header
            return None
        pos += 2 + length
    return None


def read_rgb_image(path: str | Path) -> np.ndarray:
    """An image file (PNG, JPEG, ...) as (H, W, 3) uint8 RGB.

    Args:
        path: The image file.

    Returns:
        Its pixels, RGB (OpenCV reads BGR: the channels are reversed).

    Raises:
        InputNotFoundError: ``path`` is not a file.
        InputLogError: OpenCV cannot read it as an image.
    """
    import cv2  # noqa: PLC0415

    path = Path(path)
    if not path.is_file():
        raise InputNotFoundError(f"{path}: image file not found")
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InputLogError(f"{path}: not an image file OpenCV can read")
    return np.ascontiguousarray(bgr[:, :, ::-1])
