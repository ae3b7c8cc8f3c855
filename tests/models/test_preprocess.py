"""Encoder inputs: the reference's PIL bilinear resize reproduced in 8 bits, and the CLIP input sizes."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from otas_logs.errors import ShapeError, UsageError
from otas_logs.models.preprocess import (
    check_image_batch,
    resize,
    resize_float,
    rounded_bilinear,
    short_side_size,
    to_image_batch,
    to_uint8_batch,
    unit_float,
)


def _frame(height, width, seed=0):
    """A natural-looking frame: smooth colour fields, edges and noise."""
    rng = np.random.default_rng(seed)
    coarse = rng.random((height // 8 + 1, width // 8 + 1, 3))
    rows = np.linspace(0, coarse.shape[0] - 1, height).astype(int)
    cols = np.linspace(0, coarse.shape[1] - 1, width).astype(int)
    smooth = coarse[rows][:, cols] * 255
    return np.clip(smooth + rng.normal(scale=12, size=smooth.shape), 0, 255).astype(np.uint8)


@pytest.mark.parametrize(
    ("size", "target"), [((720, 1280), (224, 224)), ((720, 1280), (224, 398)), ((120, 160), (224, 298))]
)
def test_bilinear_resize_is_pils(size, target):
    """torchvision's Resize on a PIL image (the reference) is Pillow's antialiased 8-bit bilinear."""
    rgb = _frame(*size)
    pil = np.asarray(Image.fromarray(rgb).resize(target[::-1], Image.BILINEAR)).astype(np.int32)
    ours = resize(to_image_batch(rgb[None], torch.device("cpu")), *target)
    levels = ours[0].permute(1, 2, 0).mul(255).numpy()
    np.testing.assert_allclose(levels, np.round(levels), atol=1e-4)  # 8-bit values
    diff = np.abs(np.round(levels).astype(np.int32) - pil)
    assert (diff == 0).all()


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_a_batch_is_resized_frame_by_frame_as_pil_does_on_any_number_of_threads(threads, monkeypatch):
    frames = np.stack([_frame(120, 160, seed) for seed in range(5)])
    monkeypatch.setattr(torch, "get_num_threads", lambda: threads)  # the width of the resize pool
    ours = resize(to_uint8_batch(frames, torch.device("cpu")), 56, 72).mul(255).round().to(torch.uint8)
    for frame, got in zip(frames, ours, strict=True):
        pil = np.asarray(Image.fromarray(frame).resize((72, 56), Image.BILINEAR))
        assert np.array_equal(got.permute(1, 2, 0).numpy(), pil)


def test_the_float_kernel_for_other_devices_is_within_one_grey_level_of_pil():
    """What CUDA runs, checked here on CPU tensors: float bilinear rounded to 8 bits."""
    rgb = _frame(720, 1280, seed=2)
    pil = np.asarray(Image.fromarray(rgb).resize((398, 224), Image.BILINEAR)).astype(np.int32)
    ours = rounded_bilinear(to_image_batch(rgb[None], torch.device("cpu")), 224, 398)[0] * 255
    diff = np.abs(ours.permute(1, 2, 0).numpy().round().astype(np.int32) - pil)
    assert diff.max() <= 1 and (diff == 0).mean() > 0.5


def test_resize_is_identity_at_the_target_size_and_bicubic_stays_an_option():
    images = torch.rand(1, 3, 224, 298)
    assert resize(images, 224, 298) is images
    bicubic = resize(images, 100, 120, "bicubic")
    assert bicubic.shape == (1, 3, 100, 120) and float(bicubic.min()) >= 0 and float(bicubic.max()) <= 1
    with pytest.raises(ValueError, match="bilinear"):
        resize(images, 100, 120, "lanczos")


def test_sam_inputs_are_resized_in_float_as_its_transforms_do():
    from torchvision.transforms import Resize

    images = torch.rand(2, 3, 90, 130)
    expected = torch.stack([Resize((64, 64))(image) for image in images])
    torch.testing.assert_close(resize_float(images, 64, 64), expected)


@pytest.mark.parametrize(
    ("height", "width", "floor", "rounded"),
    [
        (480, 640, (224, 298), (224, 304)),
        (720, 1280, (224, 398), (224, 400)),
        (224, 298, (224, 298), (224, 304)),
        (640, 480, (298, 224), (304, 224)),
        (1024, 1024, (224, 224), (224, 224)),
    ],
)
def test_short_side_sizes_of_both_rules(height, width, floor, rounded):
    assert short_side_size(height, width, 224, 16, "floor") == floor
    assert short_side_size(height, width, 224, 16, "round") == rounded


def test_the_uint8_batch_is_a_channels_first_view_of_the_frames() -> None:
    frames = np.stack([_frame(48, 64, seed) for seed in range(3)])
    batch = to_uint8_batch(frames, torch.device("cpu"))
    assert batch.shape == (3, 3, 48, 64) and batch.dtype == torch.uint8
    assert batch.data_ptr() == torch.from_numpy(frames).data_ptr()  # no copy on the CPU
    assert torch.equal(unit_float(batch), to_image_batch(frames, torch.device("cpu")))
    with pytest.raises(ShapeError, match="uint8"):
        to_uint8_batch(frames.astype(np.float32), torch.device("cpu"))


@pytest.mark.parametrize("kernel", ["bilinear", "bicubic"])
@pytest.mark.parametrize("target", [(224, 224), (224, 398), (48, 64)])
def test_resizing_uint8_levels_equals_resizing_their_float_batch(kernel, target) -> None:
    levels = to_uint8_batch(np.stack([_frame(48, 64, 1), _frame(48, 64, 2)]), torch.device("cpu"))
    assert torch.equal(resize(levels, *target, kernel), resize(unit_float(levels), *target, kernel))
    assert resize(levels, *target, kernel).dtype == torch.float32


def test_an_integer_batch_other_than_uint8_is_refused() -> None:
    with pytest.raises(UsageError, match=r"dtype torch.int32; expected uint8 levels or float"):
        check_image_batch(torch.zeros(1, 3, 4, 4, dtype=torch.int32))
