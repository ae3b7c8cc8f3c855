"""Device and precision for model inference: bf16 autocast on CUDA, fp32 on CPU unless asked."""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import platform
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import torch

from otas_logs.config.preset import Precision
from otas_logs.errors import UsageError

__all__ = ["Runtime", "bf16_supported", "import_torch_dynamo", "keep_freed_cpu_memory", "resolve_device"]

# glibc's mallopt parameters (malloc.h).
_M_TRIM_THRESHOLD = -1
_M_MMAP_MAX = -4

_INDUCTOR_CACHE = "TORCHINDUCTOR_CACHE_DIR"


def resolve_device(text: str) -> torch.device:
    """``cpu``, ``cuda`` or ``cuda:N``; CUDA must be present when named."""
    try:
        device = torch.device(text)
    except RuntimeError as err:
        raise UsageError(f"`device` {text}: not a torch device name (cpu, cuda, cuda:1)") from err
    if device.type == "cuda" and not torch.cuda.is_available():
        raise UsageError(f"`device` {text}: CUDA is not available on this machine")
    if device.type not in ("cpu", "cuda"):
        raise UsageError(f"`device` {text}: only cpu and cuda are supported")
    return device


@dataclass(frozen=True)
class Runtime:
    """Where and in what precision the models run: ``inference()`` is the context they run in.

    Attributes:
        device: The torch device (cpu or cuda; see :func:`resolve_device`).
        precision: "auto": bf16 autocast on CUDA, fp32 on CPU; "fp32": no autocast; "bf16": bf16
            autocast on either device (on a CPU without native bf16 only slower, see :func:`bf16_supported`).
    """

    device: torch.device
    precision: Precision = "auto"

    @property
    def autocast_dtype(self) -> torch.dtype | None:
        if self.precision == "fp32" or (self.precision == "auto" and self.device.type != "cuda"):
            return None
        return torch.bfloat16

    @property
    def precision_name(self) -> str:
        return "fp32" if self.autocast_dtype is None else "bf16-autocast"

    @contextlib.contextmanager
    def inference(self) -> Iterator[None]:
        dtype = self.autocast_dtype
        with torch.inference_mode():
            if dtype is None:
                yield
            else:
                with torch.autocast(self.device.type, dtype=dtype):
                    yield

    def describe(self) -> str:
        """What runs, for a one-line message: ``cpu, fp32`` (with the bf16 hint where it applies)."""
        text = f"{self.device}, {self.precision_name}"
        if self.precision == "auto" and self.device.type == "cpu" and bf16_supported(self.device):
            text += ' (native bf16 here: runtime.precision = "bf16" is faster, other masks: docs/models.md)'
        return text

    def synchronize(self) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)


def bf16_supported(device: torch.device) -> bool:
    """bf16 autocast is worth it on CUDA, or on a CPU with native bf16 (AVX-512 BF16 or AMX);
    elsewhere it is emulated and only slower."""
    if device.type == "cuda":
        return True
    return _cpu_has_native_bf16()


@functools.cache
def _cpu_has_native_bf16() -> bool:
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:  # not Linux: no cheap way to tell, so do not claim it
        return False
    return "avx512_bf16" in flags or "amx_bf16" in flags


@functools.cache
def keep_freed_cpu_memory() -> bool:
    """Make glibc keep freed memory for reuse instead of giving it back to the kernel; True if done.

    An encoder's activations are tens of MB each. glibc serves blocks that large with fresh
    ``mmap`` pages and unmaps them on free, so every layer of every batch page-faults its output
    again: 20,000-660,000 faults per batch of 720p frames (0.2 s of kernel time for one CLIP batch
    of four). With ``mmap`` off and trimming only above 2 GB the process reuses its pages (0-8,000
    faults per batch once warm, as its heap still grows now and then): on the
    2-core CPU the encoders took 7% less time for 60-185 MB more peak RSS. Process-wide and
    permanent, so :func:`~otas_logs.models.build.build_encoders` does it once, for CPU models;
    ``OTAS_KEEP_FREED_MEMORY=0`` in the environment leaves the allocator alone. Elsewhere than
    glibc it does nothing (a preloaded jemalloc or tcmalloc ignores glibc's settings).
    """
    if os.environ.get("OTAS_KEEP_FREED_MEMORY", "1") == "0":
        return False
    if not sys.platform.startswith("linux") or platform.libc_ver()[0] != "glibc":
        return False
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(_M_MMAP_MAX, 0)) and bool(mallopt(_M_TRIM_THRESHOLD, 2**31 - 1))


def import_torch_dynamo() -> None:
    """Import ``torch._dynamo`` without making the empty ``$TMPDIR/torchinductor_<user>`` folder.

    torchvision imports it, and so do timm, open_clip and SAM 2.1; at import it makes torch's
    compile cache folder (``DynamoCache`` in ``torch/_dynamo/package.py``), though nothing here
    compiles. For that import only, torch's variable for the folder names the temporary directory
    itself, which exists, so nothing is made (and nothing is left to remove if a signal ends the
    import); then it is unset, so a later ``torch.compile`` has torch's default. A folder the user
    chose with the variable is left to torch. :mod:`otas_logs.models.build` calls this first.
    """
    if "torch._dynamo" in sys.modules or _INDUCTOR_CACHE in os.environ:
        return
    os.environ[_INDUCTOR_CACHE] = tempfile.gettempdir()
    try:
        import torch._dynamo  # noqa: F401, PLC0415
    finally:
        os.environ.pop(_INDUCTOR_CACHE, None)
