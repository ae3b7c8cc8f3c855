"""Building the encoders and refiner a preset names, from one weights source, on one device."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from otas_logs.config.preset import Preset
from otas_logs.models.catalog import CATALOG
from otas_logs.models.protocols import DenseLanguageEncoder, MaskRefiner, TextEncoder, VisionEncoder
from otas_logs.models.runtime import Runtime
from otas_logs.models.weights import WeightsSource, warn_random_weights

__all__ = ["EncoderSet", "build_encoders", "software_version"]


@dataclass(frozen=True)
class EncoderSet:
    vision: VisionEncoder
    language: DenseLanguageEncoder
    text: TextEncoder
    refiner: MaskRefiner | None
    runtime: Runtime
    weights: WeightsSource

    def provenance(self) -> dict[str, Any]:
        """What made an output: model ids, weights source, device and precision."""
        return {
            "vision_model": self.vision.model_id,
            "language_model": self.language.model_id,
            "refiner_model": self.refiner.model_id if self.refiner is not None else "none",
            "weights": self.weights.describe(),
            "random_weights": self.weights.is_random,
            "weights_seed": self.weights.seed if self.weights.is_random else None,
            "device": str(self.runtime.device),
            "precision": self.runtime.precision_name,
        }


def build_encoders(
    preset: Preset, weights: WeightsSource, runtime: Runtime, *, warn: bool = True
) -> EncoderSet:
    """Load every model of ``preset``; with random weights, print the warning once."""
    from otas_logs.models.clip import build_clip  # noqa: PLC0415  (each pulls in a heavy library)
    from otas_logs.models.dino import build_dinov2  # noqa: PLC0415

    enc = preset.encoders
    if weights.is_random and warn:
        warn_random_weights()
    vision = build_dinov2(CATALOG[enc.vision], weights, runtime, input_size_px=enc.vision_size_px)
    clip = build_clip(
        CATALOG[enc.language],
        weights,
        runtime,
        short_side_px=enc.language_short_side_px,
        normalization=enc.clip_normalization,
    )
    refiner = None
    if preset.refine.refiner != "none":
        from otas_logs.models.sam2_refiner import build_sam2_refiner  # noqa: PLC0415

        refiner = build_sam2_refiner(
            CATALOG[preset.refine.refiner], weights, runtime, mask_logit=preset.refine.mask_logit
        )
    return EncoderSet(
        vision=vision, language=clip, text=clip, refiner=refiner, runtime=runtime, weights=weights
    )


def software_version() -> str:
    from importlib.metadata import PackageNotFoundError, version  # noqa: PLC0415

    try:
        return version("otas-logs")
    except PackageNotFoundError:
        return "unknown"
