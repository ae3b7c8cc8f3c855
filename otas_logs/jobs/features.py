"""``otas-logs features``: run the stages on one image file and save every intermediate array.

Researchers compare backbones and implementations with it; tests use it too. The arrays:
``dino_tokens`` (h x w x 384, before normalisation and interpolation), ``clip_dense`` (h' x w' x 512,
before resampling), ``labels`` (d x d), ``pooled`` (k x 512), ``text`` (one row per prompt),
``similarity`` (d x d; C x d x d with several classes) and ``mask`` (H x W labels, 0 = background).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from otas_logs.config.preset import Preset
from otas_logs.models.build import EncoderSet, software_version
from otas_logs.stages.pipeline import Otas2D
from otas_logs.stages.prompting import PromptSet
from otas_logs.writers.atomic import atomic_output

__all__ = ["FeatureArrays", "compute_features", "describe", "write_features"]


@dataclass(frozen=True)
class FeatureArrays:
    arrays: dict[str, np.ndarray]
    provenance: dict[str, object]


def compute_features(
    rgb: np.ndarray, preset: Preset, encoders: EncoderSet, prompts: PromptSet | None, *, source: str = ""
) -> FeatureArrays:
    """Run the OTAS stages on one image and keep every intermediate array (``otas-logs features``).

    Args:
        rgb: The image, (H, W, 3) uint8 RGB (:func:`otas_logs.sources.images.read_rgb_image`).
        preset: The preset the stages follow.
        encoders: The models.
        prompts: The classes; None: ``text`` is empty and no similarity, scores or mask are computed.
        source: Where the image came from, for the provenance.

    Returns:
        The arrays by name (``dino_tokens``, ``clip_dense``, ``labels``, ``pooled``, ``text``,
        ``prompts``; with prompts also ``similarity``, ``scores``, ``mask``, ``class_names``) and the
        run's provenance.
    """
    pipeline = Otas2D(preset, encoders, prompts)
    result = pipeline.run(rgb[None], keep_features=True)
    encoded, alignment = result.encoded, result.alignments[0]
    assert encoded is not None  # keep_features=True always keeps them
    texts = prompts.texts() if prompts is not None else []
    arrays: dict[str, np.ndarray] = {
        "dino_tokens": encoded.dino_tokens[0].cpu().numpy(),
        "clip_dense": encoded.clip_dense[0].cpu().numpy(),
        "labels": alignment.labels,
        "pooled": alignment.pooled,
        "text": encoders.text.encode_text(texts).cpu().numpy().astype(np.float32),
        "prompts": np.array(texts, dtype=np.str_),
    }
    if result.segmentations is not None:
        seg = result.segmentations[0]
        single = len(seg.class_names) == 1
        arrays["similarity"] = seg.similarity[0] if single else seg.similarity
        arrays["scores"] = seg.scores[0] if single else seg.scores
        arrays["mask"] = seg.labels
        arrays["class_names"] = np.array(seg.class_names, dtype=np.str_)
    provenance = {
        "software": "otas-logs",
        "software_version": software_version(),
        "preset": preset.name,
        "preset_config": preset.to_dict(),
        "prompts": prompts.to_dict() if prompts is not None else None,
        "source": source,
        "image_size": [int(rgb.shape[1]), int(rgb.shape[0])],
        **encoders.provenance(),
    }
    return FeatureArrays(arrays=arrays, provenance=provenance)


def write_features(features: FeatureArrays, out: str | Path, *, overwrite: bool = False) -> Path:
    """Save as .npz (no pickles: strings are unicode arrays, provenance is a JSON string).

    The file is written under a temporary name and renamed when complete.

    Args:
        features: What :func:`compute_features` returned.
        out: The .npz file to write.
        overwrite: Whether an existing ``out`` may be replaced.

    Returns:
        ``out``, as a path.

    Raises:
        OutputExistsError: ``out`` exists and ``overwrite`` is False.
        UsageError: ``out`` is a directory.
        OutputError: ``out`` cannot be written.
    """
    out = Path(out)
    payload = dict(features.arrays)
    payload["provenance"] = np.array(json.dumps(features.provenance))
    payload["random_weights"] = np.array(bool(features.provenance.get("random_weights")))
    with atomic_output(out, overwrite=overwrite) as temporary, temporary.open("wb") as handle:
        # numpy's stub matches **kwds against allow_pickle (a bool) too; no array has that name
        np.savez_compressed(handle, **payload)  # type: ignore[arg-type]
    return out


def describe(features: FeatureArrays) -> Sequence[str]:
    """One line per array: name, shape, dtype."""
    return [f"{name:12} {tuple(a.shape)!s:18} {a.dtype}" for name, a in features.arrays.items()]
