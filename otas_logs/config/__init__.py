"""Pipeline configuration: presets loaded strictly from ``pipelines/*.toml``."""

from otas_logs.config.preset import (
    AlignmentConfig,
    ClassPrompt,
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
    "ClassPrompt",
    "EncoderConfig",
    "Preset",
    "PromptConfig",
    "RefineConfig",
    "RuntimeConfig",
    "SpatialConfig",
    "load_preset",
    "preset_names",
]
