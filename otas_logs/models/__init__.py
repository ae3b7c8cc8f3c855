"""Encoders (DINOv2, MaskCLIP dense CLIP, CLIP text), the SAM 2.1 refiner, and where weights come from.

timm, open_clip and sam2 load when a model is built; :class:`otas_logs.ModelSetup` builds a run's.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from otas_logs._lazy import lazy_exports

if TYPE_CHECKING:  # the names as the type checker sees them; imported on first use
    from otas_logs.models.build import EncoderSet as EncoderSet
    from otas_logs.models.build import build_encoders as build_encoders
    from otas_logs.models.build import build_refiner as build_refiner
    from otas_logs.models.build import build_text_encoder as build_text_encoder
    from otas_logs.models.fetch import check_weights as check_weights
    from otas_logs.models.fetch import fetch_weights as fetch_weights
    from otas_logs.models.runtime import Runtime as Runtime
    from otas_logs.models.weights import WeightsSource as WeightsSource

# name -> the module that defines it (imported when the name is first used: they load torch)
_EXPORTS = {
    "EncoderSet": "otas_logs.models.build",
    "build_encoders": "otas_logs.models.build",
    "build_text_encoder": "otas_logs.models.build",
    "build_refiner": "otas_logs.models.build",
    "Runtime": "otas_logs.models.runtime",
    "WeightsSource": "otas_logs.models.weights",
    "check_weights": "otas_logs.models.fetch",
    "fetch_weights": "otas_logs.models.fetch",
}
__all__ = [
    "EncoderSet",
    "Runtime",
    "WeightsSource",
    "build_encoders",
    "build_refiner",
    "build_text_encoder",
    "check_weights",
    "fetch_weights",
]
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
