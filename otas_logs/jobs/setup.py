"""What a model run uses: the preset, the weights source and the runtime, resolved once.

The library and the CLI resolve them the same way: ``device="auto"`` is CUDA when available, else
the CPU; ``weights="auto"`` is the hub when its caches hold every model or it answers, else seeded
random weights (with a warning); with ``made_with``, the weights that made a stored output are
taken when they load nothing from a path the output names (seeded random, the hub); an output made
with a checkpoint folder needs ``--weights DIR``, whose files are checked against the SHA-256
digests its provenance records before anything loads.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from otas_logs.config.classes import load_classes
from otas_logs.config.preset import Precision, Preset, load_preset, preset_from_table
from otas_logs.errors import InputLogError, UsageError, described
from otas_logs.formats.provenance import Provenance
from otas_logs.models.build import EncoderSet, build_encoders, build_refiner, build_text_encoder
from otas_logs.models.catalog import models_for
from otas_logs.models.protocols import MaskRefiner, TextEncoder
from otas_logs.models.runtime import Runtime, resolve_device
from otas_logs.models.weights import (
    WeightsSource,
    check_stored_files,
    parse_weights,
    resolve_auto,
    stored_weights,
)
from otas_logs.stages.prompting import PromptSet

__all__ = ["ModelSetup", "resolve_models"]


@dataclass(frozen=True)
class ModelSetup:
    """The preset, weights source and runtime of one model run; :meth:`build` loads the models."""

    preset: Preset
    weights: WeightsSource
    runtime: Runtime

    def build(self, *, refiner: bool = True, warn: bool = True) -> EncoderSet:
        """The preset's encoders (and its SAM 2.1 refiner unless ``refiner`` is False)."""
        preset = self.preset if refiner else self.preset.without_refiner()
        return build_encoders(preset, self.weights, self.runtime, warn=warn)

    def with_precision(self, precision: Precision) -> ModelSetup:
        """This setup on the same device at another ``precision`` (``bench precision``)."""
        return replace(self, runtime=Runtime(self.runtime.device, precision))

    def text_encoder(self, *, warn: bool = True) -> TextEncoder:
        """The preset's text encoder alone (re-prompting, queries)."""
        return build_text_encoder(self.preset, self.weights, self.runtime, warn=warn)

    def refiner(self) -> MaskRefiner | None:
        """The preset's SAM 2.1 refiner, or None when it refines nothing."""
        return build_refiner(self.preset, self.weights, self.runtime)

    def prompts(
        self,
        positive: Sequence[str] = (),
        negative: Sequence[str] = (),
        classes: str | Path | None = None,
    ) -> PromptSet | None:
        """The run's prompts: ``positive`` (one class) or a ``classes`` TOML file (named classes),
        over the preset's own; ``negative`` replaces the shared negatives. None: nothing to prompt."""
        if positive and classes:
            raise UsageError(
                "`positive` and `classes` exclude each other: one positive set, or named classes"
            )
        named = load_classes(str(classes)) if classes else None
        prompts = PromptSet.from_config(
            self.preset.prompts, positive=tuple(positive), negative=tuple(negative), classes_file=named
        )
        if prompts is None and negative:
            raise UsageError("`negative` needs positive prompts: add `positive` TEXT or `classes` FILE")
        return prompts


def resolve_models(
    preset: str | Preset | None = None,
    *,
    overrides: Sequence[str] = (),
    refine: bool = True,
    weights: str | WeightsSource | None = None,
    device: str = "auto",
    made_with: Provenance | None = None,
) -> ModelSetup:
    """Resolve a run's models: the preset, the weights source and the runtime (nothing loads yet).

    Args:
        preset: A name, a .toml path or a :class:`Preset`; None: the preset that made ``made_with``,
            if it recorded one, else ``small``.
        overrides: ``--set``-style ``KEY=VALUE`` overrides of the preset.
        refine: False: the preset without its SAM 2.1 refiner.
        weights: ``hub``, ``random``, ``auto``, a checkpoint folder or a :class:`WeightsSource`;
            None: the weights that made ``made_with`` if they are random or the hub (a folder is never
            taken from a file: :class:`~otas_logs.errors.ModelLoadError` names the files it needs),
            else the hub. A folder given with ``made_with`` must hold the files it recorded (SHA-256).
        device: ``auto`` (CUDA when available, else the CPU), ``cpu``, ``cuda`` or ``cuda:N``.
        made_with: The provenance of a stored output (an annotated log, a map) that this run
            re-prompts or queries.

    Returns:
        The run's setup; :meth:`ModelSetup.build` loads the models.

    Raises:
        InputNotFoundError: The preset file or the weights folder does not exist.
        PipelineConfigError: The preset is unknown or invalid, or an override is.
        InputLogError: ``made_with`` records a preset or weights that cannot be read.
        ModelLoadError: ``made_with`` was made with a checkpoint folder and ``weights`` is None, or
            a folder given holds other checkpoints than those it recorded (SHA-256).
        UsageError: ``device`` is not a device name, or CUDA is not available.
    """
    source = _preset(preset, overrides, refine=refine, made_with=made_with)
    weights_source = _weights(source, weights, made_with)
    return ModelSetup(
        source, weights_source, Runtime(resolve_device(_device(device)), source.runtime.precision)
    )


def _preset(
    preset: str | Preset | None,
    overrides: Sequence[str],
    *,
    refine: bool,
    made_with: Provenance | None,
) -> Preset:
    if isinstance(preset, Preset):
        return preset_from_table(preset.to_dict(), overrides, source=f"preset {preset.name!r}", refine=refine)
    if preset is None and made_with is not None and "preset_config" in made_with:
        path, stored = made_with.where, made_with["preset_config"]
        if not isinstance(stored, dict):  # another preset would answer with other settings
            raise InputLogError(
                f"{path}: provenance 'preset_config' must be a preset table, got {described(stored)}"
            )
        return preset_from_table(stored, overrides, source=f"{path} (its preset)", refine=refine)
    return load_preset(preset or "small", overrides, refine=refine)  # older outputs record none


def _weights(
    preset: Preset, weights: str | WeightsSource | None, made_with: Provenance | None
) -> WeightsSource:
    e = preset.encoders
    specs = models_for(e.vision, e.language, preset.refine.refiner)
    if weights is None and made_with is not None:
        return stored_weights(made_with, Path(made_with.where), specs[1:])  # the text model and refiner
    source = weights if isinstance(weights, WeightsSource) else parse_weights(weights or "hub")
    if made_with is not None and source.kind == "dir" and source.directory is not None:
        # before anything loads: the user's folder must hold the files that made the input
        check_stored_files(made_with, Path(made_with.where), source.directory, specs[1:])
    return resolve_auto(source, specs) if source.kind == "auto" else source


def _device(text: str) -> str:
    if text != "auto":
        return text
    import torch  # noqa: PLC0415

    return "cuda" if torch.cuda.is_available() else "cpu"
