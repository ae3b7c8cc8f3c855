"""OTAS Spatial's reference rules: the positional prior, joint clustering of every keyframe, and the
memory check that refuses a window the device cannot hold before anything is encoded."""

from __future__ import annotations

import pytest
import torch

from otas_logs.config import load_preset
from otas_logs.config.preset import SpatialConfig
from otas_logs.errors import ResourceError
from otas_logs.stages.spatial import OtasSpatial, spatial_tokens
from otas_logs.stages.window_memory import WindowMemory


def test_the_positional_prior_is_the_normalised_token_and_point_direction():
    """The reference's [token, p / |p|], L2-normalised: token (0.6, 0.8), point (0, 3, 4)."""
    token = torch.tensor([[0.6, 0.8]])
    point = torch.tensor([[0.0, 3.0, 4.0]])
    rows = spatial_tokens(token, point, SpatialConfig())
    half = 2**-0.5
    assert rows[0].tolist() == pytest.approx([0.6 * half, 0.8 * half, 0.0, 0.6 * half, 0.8 * half])
    assert torch.equal(spatial_tokens(token, point, SpatialConfig(position_weight=0.0)), token)
    scaled = spatial_tokens(token, point, SpatialConfig(position_weight=2.0))
    assert scaled[0].tolist() == pytest.approx(
        (torch.tensor([0.6, 0.8, 0.0, 1.2, 1.6]) / 5**0.5).tolist()
    )  # |[0.6, 0.8, 0, 1.2, 1.6]| = sqrt(5)


def test_the_estimate_counts_the_copies_of_a_window():
    preset = load_preset("spatial")
    memory = WindowMemory.estimate(preset, 16 * 16, 384, 14 * 24, 512)
    held = 4 * (256 * 384 + 336 * 512 + 7 * 64 * 64)
    assert memory.held_per_keyframe == held
    per_cell = 4 * 384 + 2 * 512 + 3 * 24 + 3 * 12 + 23
    assert memory.peak_per_keyframe == held + 4 * 64 * 64 * per_cell  # about 45 MB at d = 64


class _Grid:
    """Encoders that must never run: the check comes first."""

    model_id = "test/none"
    feature_dim = 384
    embed_dim = 512

    def grid_size(self, height, width):
        return 16, 16

    def encode(self, images):
        raise AssertionError("encoded although the window cannot fit")

    encode_dense = encode


def _frames(n, sample_frames):
    return [sample_frames[i % len(sample_frames)] for i in range(n)]


@pytest.fixture(scope="module")
def sample_frames(sample_bag):
    from otas_logs.frames import FrameReader

    return list(FrameReader(sample_bag))[:2]


def test_a_window_that_cannot_fit_is_refused_before_encoding(monkeypatch, cpu, sample_frames):
    from otas_logs.models.build import EncoderSet
    from otas_logs.models.weights import WeightsSource
    from otas_logs.stages import window_memory

    encoders = EncoderSet(_Grid(), _Grid(), _Grid(), None, cpu, WeightsSource("random"))
    preset = load_preset("spatial")
    peak = WindowMemory.estimate(preset, 256, 384, 256, 512).peak_per_keyframe
    monkeypatch.setattr(window_memory, "available_bytes", lambda device: int(100.5 * peak / 0.9))
    with pytest.raises(ResourceError) as info:  # the log's 250 keyframes, known before the first batch
        OtasSpatial(preset, encoders, expected_keyframes=250).add(sample_frames)
    message = str(info.value)
    assert "clustering 250 keyframes jointly" in message and "--window N, about 100 keyframes fit" in message
    assert "--min-translation-m" in message and "\n" not in message
    windowed = load_preset("spatial", ["spatial.window=50"])
    with pytest.raises(AssertionError, match="encoded although"):  # 50 fit: the check passes
        OtasSpatial(windowed, encoders, expected_keyframes=250).add(sample_frames)


def test_without_a_known_count_each_batch_is_checked_as_the_window_grows(monkeypatch, cpu, sample_frames):
    from otas_logs.models.build import EncoderSet
    from otas_logs.models.weights import WeightsSource
    from otas_logs.stages import window_memory

    encoders = EncoderSet(_Grid(), _Grid(), _Grid(), None, cpu, WeightsSource("random"))
    preset = load_preset("spatial")
    peak = WindowMemory.estimate(preset, 256, 384, 256, 512).peak_per_keyframe
    monkeypatch.setattr(window_memory, "available_bytes", lambda device: int(1.5 * peak / 0.9))
    with pytest.raises(ResourceError, match="clustering 2 keyframes jointly"):
        OtasSpatial(preset, encoders).add(sample_frames)  # keyframe gating: the count is unknown
    with pytest.raises(AssertionError, match="encoded although"):  # one keyframe fits
        OtasSpatial(preset, encoders).add(sample_frames[:1])
