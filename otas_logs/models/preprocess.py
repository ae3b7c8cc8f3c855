"""Image batches for the encoders: uint8 frames to float tensors, resizing and normalisation."""

from __future__ import annotations

import _thread
from collections.abc import Callable, Sequence
from typing import TypeVar

import numpy as np
import torch
import torch.nn.functional as F

from otas_logs.config.preset import ClipGrid, ResizeKernel
from otas_logs.errors import ShapeError, UsageError

__all__ = [
    "CLIP_MEAN",
    "CLIP_STD",
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "check_image_batch",
    "for_encoder",
    "normalize",
    "resize",
    "resize_float",
    "rounded_bilinear",
    "short_side_size",
    "to_image_batch",
    "to_uint8_batch",
    "unit_float",
]

T = TypeVar("T")
R = TypeVar("R")

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
CLIP_STD = (0.26862954, 0.26130258, 0.27577711)


def to_uint8_batch(images: Sequence[np.ndarray] | np.ndarray, device: torch.device) -> torch.Tensor:
    """(B, H, W, 3) uint8 RGB frames of one size -> (B, 3, H, W) uint8 on ``device``.

    On the CPU a channels-first view of the stacked frames (no copy): the encoders' 8-bit resize
    reads them as they are. To a GPU the bytes go through pinned memory, a quarter of the float
    batch, and the copy is asynchronous.
    """
    stacked = np.stack(list(images)) if not isinstance(images, np.ndarray) else images
    if stacked.ndim != 4 or stacked.shape[-1] != 3 or stacked.dtype != np.uint8:
        raise ShapeError("images", "(B, H, W, 3) uint8", stacked.shape)
    batch = torch.from_numpy(np.ascontiguousarray(stacked))
    if device.type == "cuda":
        batch = batch.pin_memory().to(device, non_blocking=True)
    elif device.type != "cpu":
        batch = batch.to(device)
    return batch.permute(0, 3, 1, 2)


def unit_float(images: torch.Tensor) -> torch.Tensor:
    """A (B, 3, H, W) batch as float32 in [0, 1]: uint8 levels divided by 255, float unchanged."""
    if images.dtype == torch.uint8:
        return images.float().div_(255.0)
    return images


def for_encoder(images: torch.Tensor, model: object) -> torch.Tensor:
    """``images`` as ``model`` takes them: uint8 levels if it says ``accepts_uint8``, else float in
    [0, 1] (the protocols' contract, which an encoder of one's own may rely on)."""
    return images if getattr(model, "accepts_uint8", False) else unit_float(images)


def to_image_batch(images: Sequence[np.ndarray] | np.ndarray, device: torch.device) -> torch.Tensor:
    """(B, H, W, 3) uint8 RGB frames of one size -> (B, 3, H, W) float32 in [0, 1] on ``device``."""
    return unit_float(to_uint8_batch(images, device))


def check_image_batch(images: torch.Tensor) -> None:
    if images.ndim != 4 or images.shape[1] != 3:
        raise ShapeError("images", "(B, 3, H, W)", tuple(images.shape))
    if images.dtype != torch.uint8 and not images.is_floating_point():
        raise UsageError(f"images: dtype {images.dtype}; expected uint8 levels or float in [0, 1]")


def resize(images: torch.Tensor, height: int, width: int, kernel: ResizeKernel = "bilinear") -> torch.Tensor:
    """Antialiased resize of a (B, 3, H, W) batch, uint8 levels or float in [0, 1], to float in [0, 1].

    ``bilinear`` is the reference's input path, torchvision's ``Resize`` on a PIL image: on CPU it
    is Pillow's own 8-bit bilinear resampling, value for value (torch's uint8 kernel keeps fewer
    bits in its weights and differs in about 0.2% of the values, which moves the tokens by 1e-2);
    on other devices the float kernel, rounded to 8 bits, within one grey level of Pillow.
    ``bicubic`` works in float and is clamped back to [0, 1].
    """
    size = (height, width)
    if kernel not in ("bilinear", "bicubic"):
        raise ValueError(f"resize kernel must be 'bilinear' or 'bicubic', got {kernel!r}")
    if images.shape[-2:] == size:
        return unit_float(images)
    if kernel == "bilinear" and images.device.type == "cpu":
        return _pillow_bilinear(images, height, width)
    images = unit_float(images)
    if kernel == "bicubic":
        out = F.interpolate(images, size=size, mode="bicubic", align_corners=False, antialias=True)
        return out.clamp_(0.0, 1.0)
    return rounded_bilinear(images, height, width)


def rounded_bilinear(images: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """torch's float antialiased bilinear, rounded to 8 bits: ``bilinear`` off the CPU."""
    out = F.interpolate(
        images * 255.0, size=(height, width), mode="bilinear", align_corners=False, antialias=True
    )
    return out.round_().clamp_(0.0, 255.0).div_(255.0)


def _pillow_bilinear(images: torch.Tensor, height: int, width: int) -> torch.Tensor:
    from PIL import Image  # noqa: PLC0415  (torchvision's dependency; only when resizing on CPU)

    if images.dtype != torch.uint8:  # float in [0, 1]: back to the 8-bit levels Pillow resamples
        images = images.mul(255.0).round_().clamp_(0.0, 255.0).to(torch.uint8)
    frames = images.permute(0, 2, 3, 1).contiguous().numpy()

    def one(frame: np.ndarray) -> np.ndarray:
        return np.asarray(Image.fromarray(frame).resize((width, height), Image.Resampling.BILINEAR))

    # Pillow resamples without the GIL: the frames of a batch go to as many threads as torch uses
    # (the model's cores are idle meanwhile): both encoders' resizes of a 720p frame took 6.4-7.3 ms
    # on one thread and 5.0 ms on two.
    out = np.stack(_map_on_threads(one, list(frames), torch.get_num_threads()))
    return torch.from_numpy(out).permute(0, 3, 1, 2).float().div_(255.0)


def _map_on_threads(fn: Callable[[T], R], items: Sequence[T], threads: int) -> list[R]:
    """``[fn(item) for item in items]`` on this thread and up to ``threads - 1`` threads started for
    the call, waited for before it returns; a worker's exception is raised here.

    No pool: a ThreadPoolExecutor's idle workers are non-daemon threads that the interpreter joins
    at exit, and a signal raised in ``Thread.start`` (which waits for the new thread) before the
    pool registered its worker left one that nothing would wake: the process never exited. These
    are ``_thread`` threads, which the interpreter never waits for, and none outlives the call, so
    a forked child inherits nothing. They are not ``threading.Thread`` s either: the calling thread
    only starts them and waits on a plain lock, both in C, so a signal's exception raised here
    cannot land inside ``threading``'s own locking (a ``Condition`` left unlocked turns it into
    "release unlocked lock"). A thread's start and wait cost 0.08 ms, a 720p frame's resize 4-13 ms.
    """
    width = min(threads, len(items))
    if width < 2:
        return [fn(item) for item in items]
    results: dict[int, R] = {}
    errors: dict[int, BaseException] = {}

    # Thread k takes items k, k + width, ...: a batch's frames are one size, so the shares take the
    # same time, and the threads share no lock that a signal could leave taken.
    def share(k: int, done: _thread.LockType) -> None:
        try:
            for i in range(k, len(items), width):
                results[i] = fn(items[i])
        except BaseException as err:  # raised again on the caller's thread
            errors[k] = err
        finally:
            done.release()

    started: list[_thread.LockType] = []
    try:
        for k in range(1, width):
            done = _thread.allocate_lock()
            done.acquire()
            _start(share, k, done, started)
        for i in range(0, len(items), width):
            results[i] = fn(items[i])
    finally:  # the workers' shares are a few frames: waiting keeps them from outliving the call
        for done in started:
            done.acquire()
    if errors:
        raise errors[min(errors)]
    return [results[i] for i in range(len(items))]


def _start(share: Callable[..., None], k: int, done: _thread.LockType, started: list) -> None:
    """Start worker ``k`` and add its lock to ``started`` (what the caller waits for).

    A signal's exception comes once the C call has returned, so the thread runs: it is waited for
    too, or the process could exit while it is inside a C library (``terminate called without an
    active exception``). A RuntimeError is the system refusing the thread: none to wait for.
    """
    try:
        _thread.start_new_thread(share, (k, done))
        started.append(done)
    except RuntimeError:
        raise
    except BaseException:
        if not started or started[-1] is not done:
            started.append(done)
        raise


def resize_float(images: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Antialiased bilinear resize in float, not quantised (torchvision ``Resize`` on a float
    tensor: what SAM 2.1's own transforms do)."""
    if images.shape[-2:] == (height, width):
        return images
    return F.interpolate(images, size=(height, width), mode="bilinear", align_corners=False, antialias=True)


def short_side_size(
    height: int, width: int, short_px: int, multiple: int, rule: ClipGrid = "floor"
) -> tuple[int, int]:
    """The (height, width) in pixels of an aspect-keeping resize with the short side at ``short_px``.

    ``floor``: the long side is ``int(short_px * long / short)`` (torchvision's ``Resize(short_px)``);
    a stride-``multiple`` patch convolution then drops the remainder. ``round``: the long side is
    rounded to the nearest multiple of ``multiple`` (at least one), so no pixel is dropped.
    """
    short, long = (height, width) if height <= width else (width, height)
    if rule == "floor":
        long_px = int(short_px * long / short)
    elif rule == "round":
        long_px = max(multiple, round(long * short_px / short / multiple) * multiple)
    else:
        raise ValueError(f"grid rule must be 'floor' or 'round', got {rule!r}")
    return (short_px, long_px) if height <= width else (long_px, short_px)


def normalize(images: torch.Tensor, mean: Sequence[float], std: Sequence[float]) -> torch.Tensor:
    m = torch.tensor(mean, device=images.device, dtype=images.dtype).view(1, 3, 1, 1)
    s = torch.tensor(std, device=images.device, dtype=images.dtype).view(1, 3, 1, 1)
    return (images - m) / s
