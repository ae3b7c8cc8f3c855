"""Metrics against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pytest

from otas_logs.errors import ShapeError
from otas_logs.eval.metrics import SegmentationScores, ratios


def test_pooled_and_per_frame_metrics_equal_hand_computed_values():
    scores = SegmentationScores(("rest", "road"))
    # frame 1: road truth 3 px; predicted 2 of them plus 1 false positive
    scores.add(np.array([[1, 1, 0], [1, 0, 0]]), np.array([[1, 1, 1], [0, 0, 0]]))
    # frame 2: no road in the truth; 1 false positive; one ignored pixel predicted road
    scores.add(np.array([[0, 1, 0], [0, 0, 1]]), np.array([[0, 0, 0], [0, 0, 255]]))
    road = scores.result(("road",))[0]
    assert (road.tp, road.fp, road.fn, road.frames_present) == (2, 2, 1, 1)
    assert road.pooled == {"iou": 2 / 5, "f_score": 4 / 7, "precision": 2 / 4, "recall": 2 / 3}
    assert road.per_frame_mean == {"iou": 2 / 4, "f_score": 4 / 6, "precision": 2 / 3, "recall": 2 / 3}
    rest = scores.result(("rest",))[0]
    assert (rest.tp, rest.fp, rest.fn) == (6, 1, 2)  # the ignored pixel counts for no class


def test_undefined_ratios_are_nan_and_absent_predictions_score_zero():
    assert all(math.isnan(v) for v in ratios(0, 0, 0).values())
    scores = SegmentationScores(("rest", "road"))
    scores.add(np.zeros((2, 2), np.uint8), np.array([[1, 0], [0, 0]]))
    road = scores.result(("road",))[0]
    assert math.isnan(road.pooled["precision"]) and road.pooled["iou"] == 0.0
    assert road.per_frame_mean["precision"] == 0.0  # present but never predicted
    with pytest.raises(ShapeError):
        scores.add(np.zeros((2, 3), np.uint8), np.zeros((2, 2), np.uint8))
