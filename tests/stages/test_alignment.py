"""Grid resampling conventions and the token-alignment result."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from otas_logs.config.preset import AlignmentConfig
from otas_logs.errors import ShapeError
from otas_logs.stages.alignment import align_tokens, clip_to_grid, floor_lookup, to_grid
from otas_logs.stages.refine import upsample_scores


def test_nearest_resampling_takes_the_cell_under_each_output_cells_centre():
    h, w, d = 14, 19, 16
    index = torch.arange(h * w, dtype=torch.float32).reshape(1, h, w, 1)
    out = to_grid(index, d, "nearest-exact")[0, ..., 0].long()
    rows = np.floor((np.arange(d) + 0.5) * h / d).astype(int)
    cols = np.floor((np.arange(d) + 0.5) * w / d).astype(int)
    np.testing.assert_array_equal(out.numpy(), rows[:, None] * w + cols[None, :])


def test_the_reference_lookup_reads_clip_cell_floor_of_i_h_over_d():
    """1280x720: CLIP's 14 x 24 grid to d = 16 (src/model.py: floor(i * h / d), clamped)."""
    assert floor_lookup(24, 16).tolist() == [0, 1, 3, 4, 6, 7, 9, 10, 12, 13, 15, 16, 18, 19, 21, 22]
    assert floor_lookup(14, 16).tolist() == [0, 0, 1, 2, 3, 4, 5, 6, 7, 7, 8, 9, 10, 11, 12, 13]
    assert floor_lookup(18, 32).tolist() == [(i * 18) // 32 for i in range(32)]
    assert floor_lookup(64, 64).tolist() == list(range(64))  # RELLIS: CLIP at its native 64 x 64
    h, w = 14, 24
    index = torch.arange(h * w, dtype=torch.float32).reshape(1, h, w, 1)
    out = clip_to_grid(index, 16, "floor")[0, ..., 0].long()
    rows, cols = floor_lookup(h, 16).numpy(), floor_lookup(w, 16).numpy()
    np.testing.assert_array_equal(out.numpy(), rows[:, None] * w + cols[None, :])
    assert torch.equal(clip_to_grid(index, 16, "nearest-exact"), to_grid(index, 16, "nearest-exact"))
    with pytest.raises(ValueError, match="CLIP lookup"):
        clip_to_grid(index, 16, "bilinear")


def test_bilinear_grid_and_upsampling_put_cell_centres_on_pixel_centres():
    grid = torch.tensor([[[[1.0, 0.0], [1.0, 0.0]]]])  # (B, C, 2, 2): left column 1
    up = upsample_scores(grid, 4, 4)[0, 0, 0]
    assert torch.allclose(up, torch.tensor([1.0, 0.75, 0.25, 0.0]))  # align_corners=True gives 1, 2/3, 1/3, 0
    tokens = torch.tensor([[[[1.0], [0.0]], [[1.0], [0.0]]]])  # (B, 2, 2, C)
    assert torch.allclose(to_grid(tokens, 4, "bilinear")[0, 0, :, 0], torch.tensor([1.0, 0.75, 0.25, 0.0]))


def test_tokens_are_normalised_before_or_after_the_resize_as_the_preset_says():
    """alignment.token_normalization: "native" (the reference) normalises each token at the
    encoder's grid and interpolates the unit vectors, so the cells between them are shorter than
    1; "resampled" (the paper's order) interpolates first and normalises every cell."""
    from otas_logs.stages.alignment import visual_grid

    tokens = torch.tensor([[[[3.0, 0.0], [0.0, 1.0]]]])  # (1, 1, 2, 2): two tokens of norms 3 and 1
    native = visual_grid(tokens, 4, "native")
    resampled = visual_grid(tokens, 4, "resampled")
    assert torch.allclose(native[0, 0, 0], torch.tensor([1.0, 0.0]))
    middle = native[0, 0, 1]  # 0.75 of the first unit vector and 0.25 of the second
    assert torch.allclose(middle, torch.tensor([0.75, 0.25])) and middle.norm() < 0.8
    assert torch.allclose(resampled.norm(dim=-1), torch.ones(1, 4, 4))
    expected = torch.nn.functional.normalize(torch.tensor([0.75 * 3.0, 0.25]), dim=0)
    assert torch.allclose(resampled[0, 0, 1], expected)
    same = visual_grid(tokens, 2, "native"), visual_grid(tokens, 2, "resampled")
    assert torch.allclose(*same)  # d = the native grid (small): the order does not matter


def test_align_tokens_shapes_and_types():
    torch.manual_seed(0)
    config = AlignmentConfig(grid_size=16, clusters=24, pca_components=12)
    result = align_tokens(torch.randn(2, 16, 16, 384), torch.randn(2, 14, 25, 512), config)
    assert result.labels.shape == (2, 16, 16) and result.pooled.shape == (2, 24, 512)
    frames = result.frames()
    assert frames[0].labels.dtype == np.uint8 and frames[0].pooled.dtype == np.float32
    norms = np.linalg.norm(frames[0].pooled, axis=1)
    present = result.present[0].numpy()
    np.testing.assert_allclose(norms[present], 1.0, atol=1e-5)
    assert set(np.unique(frames[0].labels)) == set(np.flatnonzero(present))


def test_align_tokens_refuses_mismatched_batches():
    config = AlignmentConfig(grid_size=4, clusters=2, pca_components=2)
    with pytest.raises(ShapeError):
        align_tokens(torch.randn(2, 4, 4, 8), torch.randn(3, 4, 4, 8), config)


@pytest.mark.parametrize("size", [(480, 640), (13, 3), (16, 16)])
def test_the_cpu_upsampling_is_torch_bilinear(size):
    """CPU score maps are resized with OpenCV (faster); it must be torch's half-pixel bilinear rule."""
    import torch.nn.functional as F

    grid = torch.rand(2, 3, 5, 7, generator=torch.Generator().manual_seed(0))
    expected = F.interpolate(grid, size=size, mode="bilinear", align_corners=False)
    got = upsample_scores(grid, *size)
    assert got.shape == expected.shape and torch.allclose(got, expected, atol=1e-5)
