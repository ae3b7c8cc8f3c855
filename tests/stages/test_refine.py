"""Stage 8: the reference's nearest upsampling of thresholded cells, SAM 2.1 mask prompts, refinement."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from otas_logs.stages.refine import (
    class_prompts,
    nearest_index,
    prompt_logits,
    refine_labels,
    upsample_labels,
)


def test_nearest_upsampling_reads_cell_floor_of_i_d_over_h():
    rows = nearest_index(16, 120)
    # floor(i * 16 / 120): 7.5 rows per cell, so rows 0-7 read cell 0, rows 8-14 cell 1, row 15 cell 2
    assert rows[:8].tolist() == [0] * 8 and rows[8:15].tolist() == [1] * 7 and int(rows[15]) == 2
    np.testing.assert_array_equal(rows.numpy(), (np.arange(120) * 16) // 120)
    np.testing.assert_array_equal(nearest_index(16, 720).numpy(), (np.arange(720) * 16) // 720)
    np.testing.assert_array_equal(nearest_index(64, 480).numpy(), (np.arange(480) * 64) // 480)
    # PyTorch computes i * float32(d / H): row 115 of a 20-cell map on 575 rows reads cell 3, not 4
    assert int(nearest_index(20, 575)[115]) == 3 and (115 * 20) // 575 == 4


def test_upsampled_labels_are_the_cells_under_each_pixel():
    cells = torch.arange(12, dtype=torch.uint8).reshape(1, 3, 4)
    up = upsample_labels(cells, 7, 9)
    rows, cols = (np.arange(7) * 3) // 7, (np.arange(9) * 4) // 9
    np.testing.assert_array_equal(up[0].numpy(), cells[0].numpy()[rows][:, cols])
    assert up.dtype == torch.uint8
    expected = torch.nn.functional.interpolate(cells[:, None].float(), size=(7, 9), mode="nearest")
    assert torch.equal(up[0].float(), expected[0, 0])  # the reference's call


@pytest.mark.parametrize(
    ("d", "height", "width"), [(16, 480, 640), (20, 575, 1023), (16, 720, 1280), (16, 9, 5)]
)
def test_upsampled_labels_equal_torch_nearest_at_frame_sizes(d, height, width):
    cells = torch.randint(0, 5, (3, d, d), dtype=torch.uint8, generator=torch.Generator().manual_seed(d))
    cells = cells.transpose(1, 2)  # a strided view, as a caller's slice may be
    expected = torch.nn.functional.interpolate(cells[:, None].float(), size=(height, width), mode="nearest")
    up = upsample_labels(cells, height, width)
    assert up.shape == (3, height, width) and up.dtype == torch.uint8
    assert torch.equal(up.float(), expected[:, 0])


def test_continuous_prompt_logits_are_s_times_20_minus_10_clipped():
    s = torch.tensor([[[0.0, 1.0], [0.0, 1.0]], [[0.75, 0.75], [0.75, 0.75]]])
    logits = prompt_logits(s, 4, "continuous")
    # bilinear 2 -> 4 along a row: 0, 0.25, 0.75, 1 -> -10, -5, 5, 10, clipped to +-9.9999
    assert logits[0, 1].tolist() == pytest.approx([-9.9999, -5.0, 5.0, 9.9999], abs=1e-5)
    assert torch.allclose(logits[1], torch.full((4, 4), 5.0))
    assert torch.equal(prompt_logits(s, 4, "binary_cells"), logits)  # the same mapping of a 0/1 map


def test_binary_mask_prompt_thresholds_the_resized_mask():
    mask = torch.tensor([[[0.0, 1.0], [0.0, 1.0]]])
    logits = prompt_logits(mask, 4, "binary_mask", mask_logit=10.0)
    assert logits[0, 0].tolist() == [-10.0, -10.0, 10.0, 10.0]
    with pytest.raises(ValueError, match="mask prompt"):
        prompt_logits(mask, 4, "points")


def test_class_prompts_of_each_mode():
    normalised = torch.tensor([[[0.2, 0.9], [0.6, 0.1]], [[0.7, 0.1], [0.1, 0.8]]])  # (C=2, 2, 2)
    cells = torch.tensor([[0, 1], [1, 2]], dtype=torch.uint8)
    pixels = torch.tensor([[1, 1, 2], [0, 2, 2]], dtype=torch.uint8)
    assert torch.equal(class_prompts(normalised, pixels, cells, "continuous"), normalised)
    assert class_prompts(normalised, pixels, cells, "binary_cells").tolist() == [
        [[0.0, 1.0], [1.0, 0.0]],
        [[0.0, 0.0], [0.0, 1.0]],
    ]
    assert class_prompts(normalised, pixels, cells, "binary_mask")[1].tolist() == [[0, 0, 1], [0, 1, 1]]


class RecordingRefiner:
    """Keeps the prompts it was sent; refines each to 'logit > 0', minus the leftmost column."""

    model_id = "test/recording"
    prompt_size = 4

    def __init__(self):
        self.sent = []

    def embed(self, images):
        return None

    def refine(self, embedding, frame, logits):
        self.sent.append(logits.clone())
        masks = torch.nn.functional.interpolate(logits[:, None], size=(2, 4), mode="nearest")[:, 0] > 0
        masks[:, :, 0] = False
        return masks


def _scored():
    normalised = torch.tensor([[[[0.0, 1.0], [0.0, 1.0]], [[0.0, 0.2], [0.1, 0.3]]]])  # class 2 below 0.5
    cells = torch.tensor([[[0, 1], [0, 1]]], dtype=torch.uint8)
    pixels = torch.tensor([[[0, 0, 1, 1], [0, 0, 1, 1]]], dtype=torch.uint8)
    full = torch.rand(1, 2, 2, 4)
    return pixels, cells, normalised, full


def test_the_reference_modes_prompt_every_class_binary_mask_skips_empty_ones():
    for mode, sent in (("continuous", 2), ("binary_cells", 2), ("binary_mask", 1)):
        refiner = RecordingRefiner()
        pixels, cells, normalised, full = _scored()
        out = refine_labels(pixels, cells, normalised, full, refiner=refiner, embedding=None, mode=mode)
        assert refiner.sent[0].shape[0] == sent, mode
        assert out[0, :, 0].eq(0).all() and out[0, :, 3].eq(1).all(), mode
    continuous = RecordingRefiner()
    refine_labels(*_scored(), refiner=continuous, embedding=None, mode="continuous")
    np.testing.assert_allclose(continuous.sent[0][0, 0].numpy(), [-9.9999, -5.0, 5.0, 9.9999], atol=1e-5)


def test_overlapping_refined_classes_go_to_the_higher_score():
    class Everything(RecordingRefiner):
        def refine(self, embedding, frame, logits):
            return torch.ones(logits.shape[0], 2, 4, dtype=torch.bool)

    pixels, cells, normalised, _ = _scored()
    full = torch.zeros(1, 2, 2, 4)
    full[0, 0, :, :2] = 0.9  # class 1 wins on the left, class 2 on the right
    full[0, 1, :, 2:] = 0.9
    out = refine_labels(
        pixels, cells, normalised, full, refiner=Everything(), embedding=None, mode="continuous"
    )
    assert out[0].tolist() == [[1, 1, 2, 2], [1, 1, 2, 2]]
