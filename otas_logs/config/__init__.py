"""Pipeline configuration: presets loaded strictly from ``pipelines/*.toml``."""

from otas_logs.config.preset import (
    AlignmentConfig,
    ClassSpec,
    EncoderConfig,
    Preset,
    PromptConfig,
    RefineConfig,
    RuntimeConfig,
    SpatialConfig,
    load_preset,
    preset_names,
)

__all__ = [
    "AlignmentConfig",
    "ClassSpec",
    "EncoderConfig",
    "Preset",
    "PromptConfig",
    "RefineConfig",
    "RuntimeConfig",
    "SpatialConfig",
    "load_preset",
    "preset_names",
]
