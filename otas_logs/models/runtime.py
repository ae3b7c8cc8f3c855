"""Device and precision for model inference: bf16 autocast on CUDA, fp32 on CPU unless asked."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass

import torch

from otas_logs.config.preset import Precision
from otas_logs.errors import UsageError

__all__ = ["Runtime", "resolve_device"]


def resolve_device(text: str) -> torch.device:
    """``cpu``, ``cuda`` or ``cuda:N``; CUDA must be present when named."""
    try:
        device = torch.device(text)
    except RuntimeError as err:
        raise UsageError(f"--device {text}: not a torch device name (cpu, cuda, cuda:1)") from err
    if device.type == "cuda" and not torch.cuda.is_available():
        raise UsageError(f"--device {text}: CUDA is not available on this machine")
    if device.type not in ("cpu", "cuda"):
        raise UsageError(f"--device {text}: only cpu and cuda are supported")
    return device


@dataclass(frozen=True)
class Runtime:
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

    def synchronize(self) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
