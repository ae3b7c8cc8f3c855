"""Building the encoders and refiner a preset names, from one weights source, on one device."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from otas_logs.config.preset import Preset
from otas_logs.models.catalog import CATALOG
from otas_logs.models.protocols import DenseLanguageEncoder, MaskRefiner, TextEncoder, VisionEncoder
from otas_logs.models.runtime import Runtime, import_torch_dynamo, keep_freed_cpu_memory
from otas_logs.models.weights import WeightsSource, file_sha256, warn_random_weights

if TYPE_CHECKING:
    from otas_logs.models.clip import ClipEncoder

__all__ = ["EncoderSet", "build_encoders", "build_refiner", "build_text_encoder", "software_version"]

_log = logging.getLogger("otas_logs")  # the CLI shows these on stderr; a library user decides


@dataclass(frozen=True)
class EncoderSet:
    """The models of one preset, loaded on one runtime (see :func:`build_encoders`).

    Attributes:
        vision: The DINOv2 patch-token encoder (E_v).
        language: The dense CLIP encoder (E_vl).
        text: The CLIP text encoder (E_text); the same CLIP model as ``language``.
        refiner: The SAM 2.1 refiner, or None when the preset names none.
        runtime: The device and precision the models run with.
        weights: Where the weights came from.
        model_names: Catalog names of the loaded models (for the checkpoint files' hashes).
    """

    vision: VisionEncoder
    language: DenseLanguageEncoder
    text: TextEncoder
    refiner: MaskRefiner | None
    runtime: Runtime
    weights: WeightsSource
    model_names: tuple[str, ...] = ()  # catalog names of the loaded models (for file hashes)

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
            "refiner_precision": _refiner_precision(self.refiner),
            "language_weights": getattr(self.language, "weights", None),
            "weights_files": _file_hashes(self.weights, self.model_names),
        }


def _refiner_precision(refiner: MaskRefiner | None) -> str | None:
    """The refiner's own precision (``refine.precision``), where it has a runtime of its own."""
    runtime = getattr(refiner, "runtime", None)
    return runtime.precision_name if isinstance(runtime, Runtime) else None


def _file_hashes(weights: WeightsSource, names: tuple[str, ...]) -> dict[str, str] | None:
    """SHA-256 of each checkpoint file used with ``--weights DIR`` (None for hub and random)."""
    if weights.kind != "dir" or weights.directory is None:
        return None
    return {CATALOG[n].local_file: file_sha256(weights.directory / CATALOG[n].local_file) for n in names}


def build_encoders(
    preset: Preset, weights: WeightsSource, runtime: Runtime, *, warn: bool = True
) -> EncoderSet:
    """Load every model of ``preset``; with random weights, print the warning once.

    On a CPU it first makes glibc keep freed memory (:func:`~otas_logs.models.runtime.keep_freed_cpu_memory`).

    Args:
        preset: The preset naming the encoders and the refiner.
        weights: Where the weights come from (hub, a folder, or seeded random).
        runtime: The device and precision to run on.
        warn: Log the random-weights warning when ``weights`` is random.

    Returns:
        The vision, language and text encoders and the refiner (or None).

    Raises:
        ModelLoadError: When a model's weights are not available or do not load.
    """
    from otas_logs.models.dino import build_dinov2  # noqa: PLC0415  (pulls in a heavy library)

    enc = preset.encoders
    if weights.is_random and warn:
        warn_random_weights()
    if runtime.device.type == "cpu":
        keep_freed_cpu_memory()
    _log.info("models: %s on %s", preset.name, runtime.describe())
    import_torch_dynamo()  # before timm, open_clip and sam2 import it (through torchvision)
    vision = build_dinov2(
        CATALOG[enc.vision],
        weights,
        runtime,
        input_size_px=enc.vision_size_px,
        pos_embed=enc.dino_pos_embed,
        resize_kernel=enc.resize,
    )
    clip = _clip(preset, weights, runtime)
    refiner = build_refiner(preset, weights, runtime)
    names = (enc.vision, enc.language) + (() if refiner is None else (preset.refine.refiner,))
    return EncoderSet(vision, clip, clip, refiner, runtime, weights, names)


def build_text_encoder(
    preset: Preset, weights: WeightsSource, runtime: Runtime, *, warn: bool = True
) -> TextEncoder:
    """Only the CLIP model (for re-prompting stored tokens): no DINO, no refiner.

    Args:
        preset: The preset naming the language encoder and its settings.
        weights: Where the weights come from (hub, a folder, or seeded random).
        runtime: The device and precision to run on.
        warn: Log the random-weights warning when ``weights`` is random.

    Returns:
        The CLIP text encoder.

    Raises:
        ModelLoadError: When the CLIP weights are not available or do not load.
    """
    if weights.is_random and warn:
        warn_random_weights()
    _log.info("models: %s text encoder on %s", preset.name, runtime.describe())
    import_torch_dynamo()
    return _clip(preset, weights, runtime)


def build_refiner(preset: Preset, weights: WeightsSource, runtime: Runtime) -> MaskRefiner | None:
    """The preset's SAM 2.1 refiner, or None when it names none.

    With ``refine.precision = "fp32"`` it runs in fp32 on ``runtime``'s device, whatever
    ``runtime``'s precision.

    Args:
        preset: The preset naming the refiner (``refine.refiner``) and its precision.
        weights: Where the weights come from (hub, a folder, or seeded random).
        runtime: The device and precision of the encoders.

    Returns:
        The refiner, or None when ``refine.refiner`` is "none".

    Raises:
        ModelLoadError: When the SAM 2.1 weights are not available or do not load.
    """
    if preset.refine.refiner == "none":
        return None
    import_torch_dynamo()
    from otas_logs.models.sam2_refiner import build_sam2_refiner  # noqa: PLC0415

    if preset.refine.precision == "fp32":
        runtime = Runtime(runtime.device, "fp32")
    return build_sam2_refiner(CATALOG[preset.refine.refiner], weights, runtime)


def _clip(preset: Preset, weights: WeightsSource, runtime: Runtime) -> ClipEncoder:
    from otas_logs.models.clip import build_clip  # noqa: PLC0415

    enc = preset.encoders
    return build_clip(
        CATALOG[enc.language],
        weights,
        runtime,
        short_side_px=enc.language_short_side_px,
        normalization=enc.clip_normalization,
        grid_rule=enc.clip_grid,
        resize_kernel=enc.resize,
        weights=enc.clip_weights,
    )


def software_version() -> str:
    import otas_logs  # noqa: PLC0415

    return otas_logs.__version__
