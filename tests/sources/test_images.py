from __future__ import annotations

import struct
import zlib
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from otas_logs.errors import ImageSizeError, SchemaError
from otas_logs.frames import FrameReader
from otas_logs.sources import images
from otas_logs.sources.images import (
    compressed_size,
    compressed_to_depth_m,
    compressed_to_rgb,
    image_to_depth_m,
    image_to_rgb,
)
from tests._bagdata import copy_channels

RNG = np.random.default_rng(0)
RGB = RNG.integers(0, 256, size=(6, 8, 3), dtype=np.uint8)


def _image(
    pixels: np.ndarray,
    encoding: str,
    *,
    pad: int = 0,
    bigendian: bool = False,
    as_bytes: bool = True,
    width=None,
):
    height, width = pixels.shape[0], width or pixels.shape[1]
    row = pixels.reshape(height, -1).view(np.uint8)
    padded = np.zeros((height, row.shape[1] + pad), np.uint8)
    padded[:, : row.shape[1]] = row
    data = padded.tobytes() if as_bytes else padded.reshape(-1)
    return SimpleNamespace(
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=int(bigendian),
        step=padded.shape[1],
        data=data,
    )


@pytest.mark.parametrize(
    ("encoding", "to_wire"),
    [
        ("rgb8", lambda x: x),
        ("bgr8", lambda x: x[..., ::-1]),
        ("rgba8", lambda x: np.dstack([x, np.full(x.shape[:2], 255, np.uint8)])),
        ("bgra8", lambda x: np.dstack([x[..., ::-1], np.zeros(x.shape[:2], np.uint8)])),
    ],
)
@pytest.mark.parametrize("pad", [0, 5])
def test_colour_encodings_with_row_padding(encoding, to_wire, pad):
    wire = np.ascontiguousarray(to_wire(RGB))
    np.testing.assert_array_equal(image_to_rgb(_image(wire, encoding, pad=pad)), RGB)
    np.testing.assert_array_equal(image_to_rgb(_image(wire, encoding, pad=pad, as_bytes=False)), RGB)


def test_mono_encodings_become_gray_rgb():
    gray = RGB[..., 0]
    np.testing.assert_array_equal(image_to_rgb(_image(gray, "mono8")), np.dstack([gray] * 3))
    sixteen = (gray.astype(np.uint16) << 8).astype(">u2")
    np.testing.assert_array_equal(
        image_to_rgb(_image(sixteen, "mono16", bigendian=True)), np.dstack([gray] * 3)
    )


@pytest.mark.parametrize(
    ("encoding", "layout"),
    [("bayer_rggb8", "RGGB"), ("bayer_bggr8", "BGGR"), ("bayer_gbrg8", "GBRG"), ("bayer_grbg8", "GRBG")],
)
def test_bayer_demosaic_recovers_flat_colour(encoding, layout):
    colour = np.array([200, 120, 40], np.uint8)
    index = {"R": 0, "G": 1, "B": 2}
    mosaic = np.zeros((16, 16), np.uint8)
    for k, channel in enumerate(layout):
        mosaic[k // 2 :: 2, k % 2 :: 2] = colour[index[channel]]
    rgb = image_to_rgb(_image(mosaic, encoding))
    np.testing.assert_allclose(rgb[4:-4, 4:-4].reshape(-1, 3).mean(0), colour, atol=2)


@pytest.mark.parametrize("encoding", ["uyvy", "yuv422", "yuyv", "yuv422_yuy2"])
def test_yuv422_gray_and_chroma(encoding):
    y, u, v = 150, 128, 200  # strong V: red up, green down
    pair = [u, y, v, y] if encoding in ("uyvy", "yuv422") else [y, u, y, v]
    packed = np.tile(np.array(pair, np.uint8), (4, 4)).reshape(4, 16)
    rgb = image_to_rgb(_image(packed, encoding, width=8))
    assert rgb.shape == (4, 8, 3)
    assert rgb[..., 0].mean() > 200 and rgb[..., 1].mean() < 150
    gray = np.tile(
        np.array([128, 90, 128, 90] if encoding in ("uyvy", "yuv422") else [90, 128, 90, 128], np.uint8),
        (4, 4),
    )
    np.testing.assert_allclose(
        image_to_rgb(_image(gray.reshape(4, 16), encoding, width=8)), (90 - 16) * 255 / 219, atol=1.5
    )  # BT.601 video range, as OpenCV converts


def test_depth_encodings_and_invalid_values():
    mm = np.array([[0, 1500, 2500], [65535, 800, 3000]], np.uint16)
    depth = image_to_depth_m(_image(mm.astype(">u2"), "16UC1", bigendian=True, pad=2), max_depth_m=10.0)
    expected = np.array([[np.nan, 1.5, 2.5], [np.nan, 0.8, 3.0]], np.float32)
    np.testing.assert_allclose(depth, expected, equal_nan=True)
    metres = np.array([[np.inf, 1.25, -1.0], [np.nan, 0.0, 7.5]], np.float32)
    np.testing.assert_allclose(
        image_to_depth_m(_image(metres, "32FC1")),
        np.array([[np.nan, 1.25, np.nan], [np.nan, np.nan, 7.5]], np.float32),
        equal_nan=True,
    )


def test_unsupported_and_inconsistent_images_are_clear_errors():
    with pytest.raises(SchemaError, match="'nv12'"):
        image_to_rgb(_image(RGB[..., 0], "nv12"))
    with pytest.raises(SchemaError, match="'rgb8'"):
        image_to_depth_m(_image(RGB, "rgb8"))
    short = _image(RGB, "rgb8")
    short.step = 10
    with pytest.raises(SchemaError, match="step 10"):
        image_to_rgb(short)


def test_jpeg_and_png_compressed_colour():
    smooth = cv2.GaussianBlur(np.repeat(np.repeat(RGB, 8, 0), 8, 1), (9, 9), 3)
    for ext, fmt in ((".png", "png"), (".jpg", "rgb8; jpeg compressed bgr8")):
        _, data = cv2.imencode(ext, smooth[..., ::-1])
        msg = SimpleNamespace(format=fmt, data=data.tobytes())
        decoded = compressed_to_rgb(msg)
        assert np.abs(decoded.astype(int) - smooth).mean() < (0.01 if ext == ".png" else 4)
    with pytest.raises(SchemaError, match="not a decodable"):
        compressed_to_rgb(SimpleNamespace(format="jpeg", data=b"garbage"))


def _compressed_depth(values: np.ndarray, fmt: str, quant_a: float = 0.0, quant_b: float = 0.0):
    _, png = cv2.imencode(".png", values)
    return SimpleNamespace(format=fmt, data=struct.pack("<iff", 0, quant_a, quant_b) + png.tobytes())


def test_compressed_depth_16uc1_and_32fc1():
    mm = np.array([[0, 1234], [5000, 65000]], np.uint16)
    depth = compressed_to_depth_m(_compressed_depth(mm, "16UC1; compressedDepth png"), max_depth_m=20.0)
    np.testing.assert_allclose(depth, [[np.nan, 1.234], [5.0, np.nan]], equal_nan=True)
    quant_a, quant_b = 100.0 * 101.0, -100.0 / 10.0  # image_transport's defaults for 100 m range
    truth = np.array([[0.5, 2.0], [9.0, np.nan]], np.float32)
    encoded = np.where(np.isfinite(truth), np.round(quant_a / truth + quant_b), 0).astype(np.uint16)
    depth = compressed_to_depth_m(_compressed_depth(encoded, "32FC1; compressedDepth png", quant_a, quant_b))
    np.testing.assert_allclose(depth, truth, rtol=1e-3, equal_nan=True)


def _rvl(values: np.ndarray) -> bytes:
    """RVL as image_transport's encoder writes it (Wilson 2017), one pixel at a time."""
    words: list[int] = []
    state = {"word": 0, "nibbles": 0}

    def number(value: int) -> None:
        while True:
            nibble, value = value & 7, value >> 3
            state["word"] = ((state["word"] << 4) | nibble | (8 if value else 0)) & 0xFFFFFFFF
            state["nibbles"] += 1
            if state["nibbles"] == 8:
                words.append(state["word"])
                state.update(word=0, nibbles=0)
            if not value:
                return

    flat, i, previous = [int(v) for v in values.ravel()], 0, 0
    while i < len(flat):
        zeros = 0
        while i < len(flat) and flat[i] == 0:
            i, zeros = i + 1, zeros + 1
        number(zeros)
        run = 0
        while i + run < len(flat) and flat[i + run]:
            run += 1
        number(run)
        for value in flat[i : i + run]:
            delta = value - previous
            number(2 * delta if delta >= 0 else -2 * delta - 1)  # zigzag: small of either sign
            previous = value
        i += run
    if state["nibbles"]:
        words.append((state["word"] << (4 * (8 - state["nibbles"]))) & 0xFFFFFFFF)
    return struct.pack("<II", values.shape[1], values.shape[0]) + struct.pack(f"<{len(words)}I", *words)


def _rvl_depth(values: np.ndarray, fmt: str, quant_a: float = 0.0, quant_b: float = 0.0):
    return SimpleNamespace(format=fmt, data=struct.pack("<iff", 0, quant_a, quant_b) + _rvl(values))


def test_compressed_depth_rvl_16uc1_and_32fc1():
    """image_transport's newer codec: exact millimetres, runs of zeros, big jumps both ways."""
    mm = RNG.integers(1, 65535, size=(37, 53), dtype=np.uint16)
    mm[RNG.random(mm.shape) < 0.3] = 0
    mm[5, :] = 0  # a long invalid run
    mm[6, :10] = [1, 65534, 2, 65535, 3, 0, 0, 40000, 40001, 40002]
    depth = compressed_to_depth_m(_rvl_depth(mm, "16UC1; compressedDepth rvl"))
    expected = np.where(mm > 0, mm.astype(np.float32) / np.float32(1000.0), np.nan)
    np.testing.assert_array_equal(depth, expected)
    quant_a, quant_b = 100.0 * 101.0, -100.0 / 10.0
    truth = np.array([[0.5, 2.0, np.nan], [9.0, np.nan, 30.0]], np.float32)
    encoded = np.where(np.isfinite(truth), np.round(quant_a / truth + quant_b), 0).astype(np.uint16)
    depth = compressed_to_depth_m(_rvl_depth(encoded, "32FC1; compressedDepth rvl", quant_a, quant_b))
    np.testing.assert_allclose(depth, truth, rtol=1e-3, equal_nan=True)
    zeros = compressed_to_depth_m(_rvl_depth(np.zeros((4, 5), np.uint16), "16UC1; compressedDepth rvl"))
    assert zeros.shape == (4, 5) and np.isnan(zeros).all()


def test_damaged_rvl_is_a_one_line_error():
    mm = np.arange(1, 121, dtype=np.uint16).reshape(10, 12)
    good = _rvl_depth(mm, "16UC1; compressedDepth rvl").data
    half = 20 + (len(good) - 20) // 2 // 4 * 4  # whole words, half of them
    cut = SimpleNamespace(format="16UC1; compressedDepth rvl", data=good[:half])
    with pytest.raises(SchemaError, match=r"RVL stream ends after \d+ of 120 pixels"):
        compressed_to_depth_m(cut)
    huge = SimpleNamespace(
        format="16UC1; compressedDepth rvl", data=good[:12] + struct.pack("<II", 60000, 60000) + good[20:]
    )
    with pytest.raises(ImageSizeError, match="declares 60000x60000 pixels"):
        compressed_to_depth_m(huge)


@pytest.mark.parametrize("bigendian", [False, True])
@pytest.mark.parametrize(
    ("encoding", "order"),
    [("rgb16", [0, 1, 2]), ("bgr16", [2, 1, 0]), ("rgba16", [0, 1, 2, None]), ("bgra16", [2, 1, 0, None])],
)
def test_16_bit_colour_keeps_the_top_8_bits(encoding, order, bigendian):
    wide = RNG.integers(0, 65536, size=(6, 8, 3), dtype=np.uint16)
    planes = [wide[..., c] if c is not None else np.full(wide.shape[:2], 65535, np.uint16) for c in order]
    wire = np.dstack(planes).astype(">u2" if bigendian else "<u2")
    rgb = image_to_rgb(_image(wire, encoding, bigendian=bigendian, pad=3))
    np.testing.assert_array_equal(rgb, (wide >> 8).astype(np.uint8))


def _png_header(width: int, height: int, bit_depth: int = 1) -> bytes:
    """A PNG's signature and IHDR (grey), then an IDAT far too short for the size it declares."""
    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, 0, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    idat = zlib.compress(bytes(4096))
    return b"\x89PNG\r\n\x1a\n" + chunk + struct.pack(">I", len(idat)) + b"IDAT" + idat


def test_sizes_come_from_png_and_jpeg_headers():
    for ext in (".png", ".jpg"):
        _, data = cv2.imencode(ext, np.zeros((37, 53, 3), np.uint8))
        assert compressed_size(data.tobytes()) == (53, 37), ext
    assert compressed_size(_png_header(30000, 30000)) == (30000, 30000)
    assert compressed_size(b"RIFF....WEBP") is None
    _, jpeg = cv2.imencode(".jpg", np.zeros((37, 53, 3), np.uint8))
    data = bytearray(jpeg.tobytes())
    sof = data.index(b"\xff\xc0")
    data[sof + 5 : sof + 7] = bytes(2)  # height 0: given later by a DNL segment, so not known here
    assert compressed_size(bytes(data)) is None


def test_a_decompression_bomb_is_refused_from_its_header(monkeypatch):
    with pytest.raises(ImageSizeError, match="declares 30000x30000 pixels, more than the limit") as caught:
        compressed_to_rgb(SimpleNamespace(format="png", data=_png_header(30000, 30000)))
    assert caught.value.reason == "image too large"
    _, png = cv2.imencode(".png", np.zeros((20, 30, 3), np.uint8))
    msg = SimpleNamespace(format="png", data=png.tobytes())
    with pytest.raises(ImageSizeError, match="30x20 vs 64x48") as caught:
        compressed_to_rgb(msg, expected_size=(64, 48))
    assert caught.value.reason == "image size differs from camera info"
    monkeypatch.setattr(images, "MAX_IMAGE_PIXELS", 599)  # the limit is the module's constant
    with pytest.raises(ImageSizeError, match="limit of 599"):
        compressed_to_rgb(msg)
    depth = SimpleNamespace(format="16UC1; compressedDepth png", data=bytes(12) + png.tobytes())
    with pytest.raises(ImageSizeError, match="limit of 599"):
        compressed_to_depth_m(depth)


def test_opencv_failures_are_one_line_schema_errors():
    with pytest.raises(SchemaError, match="has no data"):
        compressed_to_rgb(SimpleNamespace(format="jpeg", data=b""))
    odd = SimpleNamespace(height=2, width=3, encoding="yuyv", is_bigendian=0, step=6, data=bytes(12))
    with pytest.raises(SchemaError, match="'yuyv' image 3x2: the width must be even") as caught:
        image_to_rgb(odd)
    assert "\n" not in str(caught.value)


def test_frames_with_bomb_headers_are_skipped_and_counted(sample_bag_compressed, tmp_path):
    bombed = tmp_path / "bomb.mcap"
    png = _png_header(9000, 8000)  # 72 M pixels: over the limit (OpenCV would allocate 216 MB)
    with open(sample_bag_compressed, "rb") as stream, open(bombed, "wb") as out:
        reader = make_reader(stream)
        writer = Writer(out)
        writer.start(profile="ros2", library="test")
        ids = copy_channels(reader.get_summary(), writer)
        replaced = 0
        for _, channel, message in reader.iter_messages():
            data = message.data
            if channel.topic.endswith("/compressed") and replaced < 3:
                at = data.index(b"\xff\xd8")  # the jpeg, after its uint8[] length
                data, replaced = data[: at - 4] + struct.pack("<I", len(png)) + png, replaced + 1
            writer.add_message(ids[channel.id], message.log_time, data, message.publish_time)
        writer.finish()
    frames = FrameReader(bombed)
    assert len(list(frames)) == len(list(FrameReader(sample_bag_compressed))) - 3
    assert frames.report.skipped["image too large"] == 3


def test_rvl_cut_inside_a_word_or_longer_than_rvl_writes_is_refused():
    mm = RNG.integers(1, 5000, size=(8, 9), dtype=np.uint16)
    good = _rvl_depth(mm, "16UC1; compressedDepth rvl").data
    for cut in (1, 2, 3):
        message = SimpleNamespace(format="16UC1; compressedDepth rvl", data=good[:-cut])
        with pytest.raises(SchemaError, match="not whole 32-bit words"):
            compressed_to_depth_m(message)
    padded = SimpleNamespace(format="16UC1; compressedDepth rvl", data=good + bytes(4 * 1000))
    with pytest.raises(SchemaError, match="longer than RVL writes"):
        compressed_to_depth_m(padded)
