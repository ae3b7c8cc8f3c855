"""``otas-logs bench precision LOG``: bf16 autocast against fp32 on a log's frames.

The same frames go through OTAS 2D twice, with the same weights, once per precision. Reported: how
many mask pixels agree (over all frames, and the worst frame), how far the bf16 tokens are from the
fp32 ones (relative L2 error, DINO and CLIP), and the seconds per frame of each after one warm-up
batch. This is what decides whether a CPU may default to bf16 (docs/models.md: only at >= 99.5%
agreement everywhere), and what a user with real weights runs to check bf16 on their own logs.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np
import torch

from otas_logs.config.preset import Precision, Preset
from otas_logs.errors import UsageError
from otas_logs.models.build import EncoderSet
from otas_logs.stages.pipeline import Otas2D
from otas_logs.stages.prompting import PromptSet

__all__ = ["AGREEMENT_FOR_DEFAULT", "PrecisionBench", "compare_precisions", "format_precision_bench"]

AGREEMENT_FOR_DEFAULT = 0.995  # bf16 may be a CPU default only with this pixel agreement everywhere


@dataclass(frozen=True)
class _Run:
    seconds_per_frame: float
    labels: list[np.ndarray]  # (H, W) uint8 per frame
    tokens: dict[str, torch.Tensor]  # "dino", "clip": all frames, float32


@dataclass(frozen=True)
class PrecisionBench:
    preset: str
    refiner: str
    weights: str
    device: str
    frames: int
    width: int
    height: int
    batch_size: int
    fp32_s_per_frame: float
    bf16_s_per_frame: float
    pixel_agreement: float  # fraction of all pixels with the same label in both precisions
    worst_frame_agreement: float
    worst_frame: int  # index in the frames given
    fp32_coverage: float  # fraction of pixels fp32 labels as a class: near 0 or 1, agreement says little
    token_error: dict[str, float]  # relative L2 error of the bf16 tokens: dino, clip

    @property
    def speedup(self) -> float:
        return self.fp32_s_per_frame / self.bf16_s_per_frame

    @property
    def bf16_could_be_default(self) -> bool:
        return self.worst_frame_agreement >= AGREEMENT_FOR_DEFAULT

    def to_json_dict(self) -> dict[str, object]:
        return {**asdict(self), "speedup": self.speedup, "bf16_could_be_default": self.bf16_could_be_default}


def compare_precisions(
    preset: Preset,
    build: Callable[[Precision], EncoderSet],
    images: Sequence[np.ndarray],
    prompts: PromptSet,
) -> PrecisionBench:
    """Run OTAS 2D on ``images`` with ``build("fp32")`` and then ``build("bf16")``, and compare.

    Only one model set is in memory at a time: the fp32 one is released before bf16 is built.

    Args:
        preset: The preset to run (its batch size groups the frames; one warm-up batch each).
        build: Builds the models for a precision, ``"fp32"`` or ``"bf16"``.
        images: The frames, (H, W, 3) uint8, all of one size.
        prompts: The classes the masks are made for.

    Returns:
        Mask pixel agreement (overall and worst frame), token errors and seconds per frame of each.

    Raises:
        UsageError: There are no frames, or frames of several sizes.
    """
    if len(images) == 0:
        raise UsageError("bench precision: no frames to compare")
    if len({im.shape for im in images}) != 1:
        raise UsageError(f"bench precision: frames of several sizes {sorted({im.shape for im in images})}")
    fp32_encoders = build("fp32")
    fp32 = _run(preset, fp32_encoders, images, prompts)
    weights, device = fp32_encoders.weights.describe(), str(fp32_encoders.runtime.device)
    refiner = preset.refine.refiner if fp32_encoders.refiner is not None else "none"
    del fp32_encoders  # one model set in memory at a time (large: SAM 2.1 Hiera-L twice otherwise)
    bf16 = _run(preset, build("bf16"), images, prompts)
    agreement = [float(np.mean(a == b)) for a, b in zip(fp32.labels, bf16.labels, strict=True)]
    worst = int(np.argmin(agreement))
    height, width = images[0].shape[:2]
    return PrecisionBench(
        preset=preset.name,
        refiner=refiner,
        weights=weights,
        device=device,
        frames=len(images),
        width=width,
        height=height,
        batch_size=preset.runtime.batch_size,
        fp32_s_per_frame=fp32.seconds_per_frame,
        bf16_s_per_frame=bf16.seconds_per_frame,
        pixel_agreement=float(np.mean(agreement)),
        worst_frame_agreement=agreement[worst],
        worst_frame=worst,
        fp32_coverage=float(np.mean([np.mean(lab > 0) for lab in fp32.labels])),
        token_error={k: _relative_error(bf16.tokens[k], fp32.tokens[k]) for k in fp32.tokens},
    )


def _run(preset: Preset, encoders: EncoderSet, images: Sequence[np.ndarray], prompts: PromptSet) -> _Run:
    pipeline = Otas2D(preset, encoders, prompts)
    batch = preset.runtime.batch_size
    pipeline.run(np.stack(images[:batch]))  # warm-up: text embeddings, allocator, kernels
    labels: list[np.ndarray] = []
    dino: list[torch.Tensor] = []
    clip: list[torch.Tensor] = []
    start = time.perf_counter()
    for first in range(0, len(images), batch):
        result = pipeline.run(np.stack(images[first : first + batch]), keep_features=True)
        assert result.segmentations is not None and result.encoded is not None, "prompts and features asked"
        labels.extend(s.labels for s in result.segmentations)
        dino.append(result.encoded.dino_tokens.float().cpu())
        clip.append(result.encoded.clip_dense.float().cpu())
    encoders.runtime.synchronize()
    seconds = time.perf_counter() - start
    return _Run(seconds / len(images), labels, {"dino": torch.cat(dino), "clip": torch.cat(clip)})


def _relative_error(got: torch.Tensor, expected: torch.Tensor) -> float:
    return float(
        torch.linalg.vector_norm(got - expected) / torch.linalg.vector_norm(expected).clamp_min(1e-30)
    )


def format_precision_bench(r: PrecisionBench) -> str:
    """Format a precision comparison for the terminal.

    Args:
        r: The result of :func:`compare_precisions`.

    Returns:
        Lines with the setup, seconds per frame and speedup, pixel agreement, token errors, and
        whether bf16 could be the default (at least ``AGREEMENT_FOR_DEFAULT`` on every frame).
    """
    verdict = (
        "yes" if r.bf16_could_be_default else f"no (needs >= {AGREEMENT_FOR_DEFAULT:.1%} on every frame)"
    )
    errors = ", ".join(f"{k} {v:.2e}" for k, v in r.token_error.items())
    return (
        f"preset {r.preset} (refiner {r.refiner}), {r.frames} frames of {r.width}x{r.height} in batches of "
        f"{r.batch_size}, {r.device}, weights {r.weights}\n"
        f"s/frame: fp32 {r.fp32_s_per_frame:.3f}, bf16 {r.bf16_s_per_frame:.3f} ({r.speedup:.2f}x)\n"
        f"mask pixels agreeing: {r.pixel_agreement:.2%} (worst frame {r.worst_frame}: "
        f"{r.worst_frame_agreement:.2%}); fp32 labels {r.fp32_coverage:.1%} of the pixels as a class\n"
        f"token relative error of bf16: {errors}\n"
        f"bf16 could be the default here: {verdict}"
    )
