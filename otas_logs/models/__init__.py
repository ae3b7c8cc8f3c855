"""Encoders (DINOv2, MaskCLIP dense CLIP, CLIP text), the SAM 2.1 refiner, and where weights come from.

timm, open_clip and sam2 load when a model is built; :class:`otas_logs.ModelSetup` builds a run's.
"""

from __future__ import annotations

from otas_logs._lazy import lazy_package

# each module and the names it exports, imported when a name is first used (these modules load torch)
__all__, __getattr__, __dir__ = lazy_package(
    __name__,
    {
        "build": ("EncoderSet", "build_encoders", "build_text_encoder", "build_refiner"),
        "runtime": ("Runtime",),
        "weights": ("WeightsSource",),
        "fetch": ("check_weights", "fetch_weights"),
    },
)
