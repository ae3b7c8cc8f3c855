"""OTAS Spatial's reference rules: the positional prior, joint clustering of every keyframe, and the
memory check that refuses a window the device cannot hold before anything is encoded."""

from __future__ import annotations

import contextlib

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


def test_the_estimate_counts_records_and_reduced_rows_not_the_copies_of_a_window():
    preset = load_preset("spatial")
    memory = WindowMemory.estimate(preset, 16 * 16, 384, 14 * 24, 512)
    assert memory.record_bytes == 4 * (256 * 384 + 336 * 512) + 64 * 64 * 25  # native grids, geometry
    assert memory.joint_bytes == 64 * 64 * (4 * 24 + 48)  # reduced rows, keys, labels: 0.56 MB
    many = memory.resident_bytes(2500) - memory.resident_bytes(1000)
    assert many == 1500 * memory.joint_bytes  # past the k-means chunk, only the rows grow
    assert memory.resident_bytes(2500) < 1.5 * 2**30  # the in-memory form held 45 MB per keyframe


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
def sample_frames_all(sample_bag):
    from otas_logs.frames import FrameReader

    return list(FrameReader(sample_bag))


@pytest.fixture(scope="module")
def sample_frames(sample_frames_all):
    return sample_frames_all[:2]


def _memory(preset):
    return WindowMemory.estimate(preset, 256, 384, 256, 512)


def test_a_window_that_cannot_fit_is_refused_before_encoding(monkeypatch, cpu, sample_frames):
    from otas_logs.models.build import EncoderSet
    from otas_logs.models.weights import WeightsSource
    from otas_logs.stages import window_memory

    encoders = EncoderSet(_Grid(), _Grid(), _Grid(), None, cpu, WeightsSource("random"))
    preset = load_preset("spatial")
    memory = _memory(preset)
    fixed = memory.resident_bytes(250) - 250 * memory.joint_bytes
    free = int((fixed + 100.5 * memory.joint_bytes) / 0.9)
    monkeypatch.setattr(window_memory, "available_bytes", lambda device: free)
    with pytest.raises(ResourceError) as info:  # the log's 250 keyframes, known before the first batch
        OtasSpatial(preset, encoders, expected_keyframes=250).add(sample_frames)
    message = str(info.value)
    assert "clustering 250 keyframes jointly" in message
    assert "even with their encoder grids spilled" in message
    assert "`spatial.window` N, about 100 keyframes fit" in message
    assert "`min_translation_m`" in message and "\n" not in message
    windowed = load_preset("spatial", ["spatial.window=50"])
    with pytest.raises(AssertionError, match="encoded although"):  # 50 fit: the check passes
        OtasSpatial(windowed, encoders, expected_keyframes=250).add(sample_frames)


def test_without_a_known_count_each_batch_is_checked_as_the_window_grows(monkeypatch, cpu, sample_frames):
    from otas_logs.models.build import EncoderSet
    from otas_logs.models.weights import WeightsSource
    from otas_logs.stages import window_memory

    encoders = EncoderSet(_Grid(), _Grid(), _Grid(), None, cpu, WeightsSource("random"))
    preset = load_preset("spatial")
    memory = _memory(preset)
    free = int((memory.resident_bytes(1) + memory.resident_bytes(2)) / 2 / 0.9)
    monkeypatch.setattr(window_memory, "available_bytes", lambda device: free)
    with pytest.raises(ResourceError, match="clustering 2 keyframes jointly"):
        OtasSpatial(preset, encoders).add(sample_frames)  # keyframe gating: the count is unknown
    with pytest.raises(AssertionError, match="encoded although"):  # one keyframe fits
        OtasSpatial(preset, encoders).add(sample_frames[:1])


def test_a_voxel_map_that_cannot_be_held_is_refused_in_one_line(monkeypatch):
    from otas_logs.stages import window_memory

    monkeypatch.setattr(window_memory, "available_bytes", lambda device: 100 * 2**20)
    WindowMemory.check_voxels(10_000, 512, torch.device("cpu"))  # 21 MB
    with pytest.raises(ResourceError) as info:
        WindowMemory.check_voxels(1_000_000, 512, torch.device("cpu"))
    message = str(info.value)
    assert message.startswith("OTAS Spatial: the voxel map would hold 1000000 voxels, about 1.97 GiB")
    assert "`spatial.voxel_size_m`" in message and "\n" not in message


def test_the_plan_says_what_is_held_and_what_is_spilled(tmp_path):
    from otas_logs.stages.window_memory import MemoryPlan

    mb = 2**20
    plan = MemoryPlan(2500, mb, mb // 2, 1000 * mb, tmp_path)
    assert plan.held == 1000
    text = plan.describe()
    assert text.startswith("memory plan: 2500 keyframes; 1.00 MB per keyframe held")
    assert f"1000 held in memory (1000 MB budget), 1500 spilled to {tmp_path} (1500 MB)" in text
    assert "all held in memory (10 MB)" in MemoryPlan(10, mb, mb, 1000 * mb, tmp_path).describe()
    assert "keyframes not known in advance" in MemoryPlan(None, mb, mb, mb, tmp_path).describe()
    assert (
        MemoryPlan(50, mb, mb, mb, tmp_path, 50).describe().startswith("memory plan: windows of 50 keyframes")
    )


def _in_memory_map(preset, encoders, frames):
    """The joint clustering on the window's stacked d x d copies (``cluster_window``, ``pool_window``),
    as OtasSpatial computed it before its passes were streamed: the definition to compare with."""
    import numpy as np
    import torch.nn.functional as F

    from otas_logs.models.preprocess import for_encoder, to_uint8_batch
    from otas_logs.stages.alignment import clip_to_grid, to_grid
    from otas_logs.stages.cells import cell_geometry
    from otas_logs.stages.spatial import cluster_window, pool_window
    from otas_logs.stages.voxels import VoxelGrid

    a, s, n = preset.alignment, preset.spatial, len(frames)
    images = to_uint8_batch([f.rgb for f in frames], torch.device("cpu"))
    vision = encoders.vision.encode(for_encoder(images, encoders.vision))
    language = encoders.language.encode_dense(for_encoder(images, encoders.language))
    stack = lambda values: torch.from_numpy(np.stack(values))  # noqa: E731
    geometry = cell_geometry(
        stack([f.depth_m for f in frames]),
        stack([f.rgb for f in frames]),
        stack([f.intrinsics.k for f in frames]),
        stack([f.world_from_camera for f in frames]),
        a.grid_size,
        max_depth_m=s.max_depth_m,
    )
    d = a.grid_size
    visual = to_grid(F.normalize(vision.float(), dim=-1), d, "bilinear").reshape(n, d * d, -1)
    cell_frames, labels = cluster_window(visual, geometry, preset)
    dense = clip_to_grid(language.float(), d, a.clip_lookup).reshape(n, d * d, -1)
    features = pool_window(dense, geometry.valid, cell_frames, labels, a.clusters)
    grid = VoxelGrid(s.voxel_size_m, encoders.language.embed_dim, origin=s.voxel_origin)
    grid.add(geometry.points_world_m[geometry.valid], features, geometry.colors_rgb[geometry.valid])
    return grid.finish(s.voxel_position)


@pytest.mark.parametrize(
    ("overrides", "budget_mb"),
    [
        ((), 1024),  # every keyframe held in memory
        (('spatial.position_mode="xyz"', "alignment.clusters=5"), 0),  # every keyframe spilled
    ],
)
def test_the_streamed_joint_clustering_gives_the_in_memory_map(
    overrides, budget_mb, random_encoders, sample_frames_all, tmp_path
):
    """The same voxels, counts and colours, and vectors within 1e-5: the streamed passes only sum in
    another order (the sample has no k-means distance tie or PCA eigenvalue near-tie)."""
    preset = load_preset(
        "spatial", ("alignment.grid_size=32", f"runtime.keyframe_memory_mb={budget_mb}", *overrides)
    )
    frames = sample_frames_all[:6]
    expected = _in_memory_map(preset, random_encoders, frames)
    passes: dict[str, list[int | None]] = {}

    @contextlib.contextmanager
    def progress(total, description):  # what the CLI's bars are told: each pass, its total, its steps
        passes[description] = [total, 0]
        yield lambda: passes[description].__setitem__(1, passes[description][1] + 1)

    with OtasSpatial(preset, random_encoders, spill_dir=tmp_path, progress=progress) as pipeline:
        for i in range(0, len(frames), 4):
            pipeline.add(frames[i : i + 4])
        assert pipeline.store.spilled == (6 if budget_mb == 0 else 0)  # one window: all pending
        streamed = pipeline.finish()
        spilled = pipeline.store.folder
    assert (spilled is not None) == (budget_mb == 0)
    assert passes["map: PCA covariance, keyframes"] == [6, 6]
    assert passes["map: PCA projection, keyframes"] == [6, 6]
    assert passes["map: pooling and voxels, keyframes"] == [6, 6]
    total, iterations = passes["map: k-means, iterations (at most)"]
    assert total == 300 and 1 <= iterations <= 300
    assert list(tmp_path.iterdir()) == []  # the spill folder is gone
    assert len(expected) > 50
    assert torch.equal(streamed.keys, expected.keys) and torch.equal(streamed.counts, expected.counts)
    assert torch.equal(streamed.colors_rgb, expected.colors_rgb)
    assert streamed.origin_m == expected.origin_m
    assert torch.allclose(streamed.points_m, expected.points_m, atol=1e-5)
    assert (streamed.features - expected.features).abs().max() < 1e-5


def test_keyframe_rows_follow_the_presets_normalisation_order():
    """Spatial's rows use alignment.token_normalization as 2D does: a 2 x 2 grid of tokens of
    norms 3 and 1 resampled to 4 x 4 gives unit rows only when normalised after the resize."""
    import numpy as np

    from otas_logs.config.preset import AlignmentConfig
    from otas_logs.stages.alignment import visual_grid
    from otas_logs.stages.joint import keyframe_tokens
    from otas_logs.stages.keyframe_store import KeyframeRecord

    vision = np.array([[[3.0, 0.0], [0.0, 1.0]], [[3.0, 0.0], [0.0, 1.0]]], dtype=np.float32)
    record = KeyframeRecord(
        vision=vision,
        language=np.zeros((1, 1, 4), np.float32),
        points_world_m=np.ones((16, 3), np.float32),
        valid=np.ones(16, bool),
        colors_rgb=np.zeros((16, 3), np.float32),
    )
    tokens_only = SpatialConfig(position_weight=0.0)
    for order in ("native", "resampled"):
        alignment = AlignmentConfig(grid_size=4, clusters=2, pca_components=2, token_normalization=order)
        rows = keyframe_tokens(record, alignment, tokens_only, torch.device("cpu"))
        expected = visual_grid(torch.from_numpy(vision)[None], 4, order).reshape(16, 2)
        assert torch.allclose(rows, expected)
        unit = torch.allclose(rows.norm(dim=-1), torch.ones(16))
        assert unit == (order == "resampled")
