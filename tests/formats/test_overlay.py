"""Overlay colours: class pixels blended with their colour, background pixels untouched."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from otas_logs.errors import ShapeError
from otas_logs.formats.overlay import encode_jpeg, overlay_jpeg, overlay_labels


def test_overlay_blends_class_pixels_only():
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (30, 40, 3), dtype=np.uint8)
    labels = np.zeros((30, 40), np.uint8)
    labels[10:, :20] = 1
    labels[:5, 30:] = 2
    colors = [(255, 0, 0), (0, 0, 255)]
    out = overlay_labels(rgb, labels, colors, alpha=0.5)
    table = np.array([(0, 0, 0), *colors], dtype=float)
    expected = rgb * 0.5 + table[labels] * 0.5
    inside = labels > 0
    assert np.abs(out[inside] - expected[inside]).max() <= 1.0
    assert np.array_equal(out[~inside], rgb[~inside])
    with pytest.raises(ShapeError):
        overlay_labels(rgb, labels[:, :10], colors)


def test_jpeg_round_trip_keeps_orientation_and_channels():
    rgb = np.zeros((16, 24, 3), np.uint8)
    rgb[:, :12] = (250, 10, 10)  # red on the left
    decoded = cv2.imdecode(np.frombuffer(encode_jpeg(rgb, 95), np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]
    assert decoded.shape == rgb.shape
    assert decoded[8, 2, 0] > 200 and decoded[8, 2, 2] < 60 and decoded[8, 20].max() < 40


def test_overlay_jpeg_is_the_overlay_encoded():
    rgb = np.full((32, 48, 3), 128, np.uint8)
    labels = np.zeros((32, 48), np.uint8)
    labels[:, 24:] = 1
    overlay = overlay_labels(rgb, labels, [(255, 0, 0)])
    decoded = cv2.imdecode(np.frombuffer(overlay_jpeg(rgb, labels, [(255, 0, 0)], quality=95), np.uint8), 1)
    assert np.abs(decoded[:, :, ::-1].astype(int) - overlay).mean() < 3  # channel order kept
