"""Encoder inputs: the reference's PIL bilinear resize reproduced in 8 bits, and the CLIP input sizes."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import torch
from PIL import Image

from otas_logs.errors import ShapeError, UsageError
from otas_logs.models.preprocess import (
    _map_on_threads,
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


def test_the_resize_threads_end_with_the_call_and_are_none_that_exit_waits_for() -> None:
    """The interpreter joins non-daemon ``threading`` threads at exit: these must not be any."""
    seen: dict[int, bool] = {}

    def slow(i: int) -> int:
        time.sleep(0.02 * (i % 3))  # the calling thread's share, items 0 and 3, is the quickest
        waited_for = {t.ident for t in threading.enumerate() if not t.daemon}
        seen[threading.get_ident()] = threading.get_ident() in waited_for
        return i

    before = threading.enumerate()
    assert _map_on_threads(slow, list(range(6)), 3) == list(range(6))
    assert threading.enumerate() == before
    main = threading.get_ident()
    assert len(seen) == 3 and seen[main] and not any(v for ident, v in seen.items() if ident != main)


@pytest.mark.parametrize("failing", [0, 4])  # a share of the calling thread, one of a started thread
def test_an_error_in_a_share_of_the_frames_reaches_the_caller(failing) -> None:
    def square(i: int) -> int:
        if i == failing:
            raise ValueError(f"item {i}")
        return i * i

    with pytest.raises(ValueError, match=f"item {failing}"):
        _map_on_threads(square, list(range(7)), 3)
    assert _map_on_threads(lambda i: i * i, list(range(7)), 3) == [i * i for i in range(7)]
    assert _map_on_threads(lambda i: i * i, [5], 3) == [25]


def _python(code: str) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, "-c", code]
    return subprocess.run(command, check=False, capture_output=True, text=True, timeout=60)


# The race that once left a run waiting forever at exit: the SIGTERM handler's exception raised
# in the main thread as it started the first resize thread (a ThreadPoolExecutor's, whose
# Thread.start waits for it, before the pool registered it), as the last thing the process did.
# Either way of starting a thread is interrupted, whichever resize uses.
_START_INTERRUPTED = """
import _thread, threading
import torch
from otas_logs.models.preprocess import resize


class Interrupt(BaseException):
    pass


def start_then_interrupt(start):
    def started(*args):
        start(*args)
        raise Interrupt
    return started


_thread.start_new_thread = start_then_interrupt(_thread.start_new_thread)
threading.Thread.start = start_then_interrupt(threading.Thread.start)
torch.set_num_threads(2)
try:
    resize(torch.zeros(4, 3, 16, 20, dtype=torch.uint8), 8, 10)
except Interrupt:
    print("exiting", flush=True)
"""


def test_a_process_interrupted_while_starting_resize_threads_exits() -> None:
    result = _python(_START_INTERRUPTED)
    assert result.returncode == 0 and result.stdout == "exiting\n", result.stderr


# Real signals raising in the main thread wherever they land in resizes, then a fork.
_SIGNALLED = """
import os, signal, sys, time
import torch
from otas_logs.models.preprocess import resize

torch.set_num_threads(3)
# frames too small for torch's own OpenMP threads, which a forked child cannot use
frames = (torch.arange(6 * 3 * 16 * 20) % 251).to(torch.uint8).reshape(6, 3, 16, 20)
expected = torch.cat([resize(frame[None], 8, 10) for frame in frames])


class Interrupt(BaseException):
    pass


armed = False


def interrupt(signum, frame):
    global armed
    if armed:  # once per resize, so that the handler never raises outside the try
        armed = False
        raise Interrupt


signal.signal(signal.SIGALRM, interrupt)
signal.setitimer(signal.ITIMER_REAL, 0.0007, 0.0007)
caught = 0
while caught < 40:
    try:
        armed = True
        resize(frames, 8, 10)
        armed = False
    except Interrupt:
        caught += 1
signal.setitimer(signal.ITIMER_REAL, 0)
assert torch.equal(resize(frames, 8, 10), expected)

child = os.fork()
if child == 0:
    os._exit(0 if torch.equal(resize(frames, 8, 10), expected) else 3)
deadline = time.monotonic() + 30
while (status := os.waitpid(child, os.WNOHANG)) == (0, 0):
    if time.monotonic() > deadline:
        os.kill(child, signal.SIGKILL)
        sys.exit("the forked child hung")
    time.sleep(0.01)
assert os.waitstatus_to_exitcode(status[1]) == 0, status
print("exiting", flush=True)
"""


def test_resizes_interrupted_by_signals_anywhere_leave_a_process_that_forks_and_exits() -> None:
    result = _python(_SIGNALLED)
    assert result.returncode == 0 and result.stdout == "exiting\n", result.stderr
