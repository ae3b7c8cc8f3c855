"""otas-logs: open-vocabulary semantic annotation of robot logs.

The public API (``docs/python-api.md``) is exported lazily: a name's module is imported when the
name is first used, so ``import otas_logs`` (and the CLI's ``--help`` and ``info``) import no torch.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from otas_logs._lazy import lazy_exports

# name -> the module that defines it
_EXPORTS = {
    # logs: one file, a rosbag2 folder, or the parts of a split recording
    "LogInput": "otas_logs.sources.log_input",
    "as_log_input": "otas_logs.sources.log_input",
    "inspect_log": "otas_logs.sources.inspect",
    "LogSummary": "otas_logs.sources.summary",
    "write_sample_bag": "otas_logs.sample",
    "SampleOptions": "otas_logs.sample",
    # frames
    "FrameReader": "otas_logs.frames.reader",
    "read_frames": "otas_logs.frames.reader",
    "ReaderOptions": "otas_logs.frames.options",
    "Frame": "otas_logs.frames.records",
    "ReadReport": "otas_logs.frames.records",
    # LiDAR scans and their labels from camera views
    "ScanReader": "otas_logs.frames.scans",
    "label_points": "otas_logs.stages.point_labels",
    "PointLabelOptions": "otas_logs.stages.point_labels",
    # presets, models, prompts
    "Preset": "otas_logs.config.preset",
    "load_preset": "otas_logs.config.preset",
    "preset_names": "otas_logs.config.preset",
    "load_classes": "otas_logs.config.classes",
    "ModelSetup": "otas_logs.jobs.setup",
    "resolve_models": "otas_logs.jobs.setup",
    "EncoderSet": "otas_logs.models.build",
    "WeightsSource": "otas_logs.models.weights",
    "PromptSet": "otas_logs.stages.prompting",
    # OTAS 2D on images
    "Otas2D": "otas_logs.stages.pipeline",
    # jobs
    "AnnotateRequest": "otas_logs.jobs.annotate",
    "AnnotateReport": "otas_logs.jobs.annotate",
    "annotate": "otas_logs.jobs.annotate",
    "PromptRequest": "otas_logs.jobs.reprompt",
    "Provenance": "otas_logs.formats.provenance",
    "read_provenance": "otas_logs.formats.provenance",
    "reprompt": "otas_logs.jobs.reprompt",
    "MapRequest": "otas_logs.jobs.map",
    "build_map": "otas_logs.jobs.map",
    "QueryRequest": "otas_logs.jobs.query",
    "map_provenance": "otas_logs.formats.stored_map",
    "query_map": "otas_logs.jobs.query",
    "LabelJob": "otas_logs.jobs.label",
    "run_label_job": "otas_logs.jobs.label",
    "LogResult": "otas_logs.jobs.label_log",
    "evaluate": "otas_logs.jobs.evaluate",
    "evaluate_map": "otas_logs.jobs.evaluate",
    "EvalRun": "otas_logs.eval.report",
    "markdown_report": "otas_logs.eval.report",
    # features of one image
    "compute_features": "otas_logs.jobs.features",
    "write_features": "otas_logs.jobs.features",
    # progress: the factories jobs take (the library's default shows nothing; the CLI's is tqdm)
    "Progress": "otas_logs.progress",
    "no_progress": "otas_logs.progress",
    "frame_progress": "otas_logs.progress",
    # errors
    "OtasError": "otas_logs.errors",
    "UsageError": "otas_logs.errors",
    "InputLogError": "otas_logs.errors",
    "SchemaError": "otas_logs.errors",
    "PipelineConfigError": "otas_logs.errors",
    "ModelLoadError": "otas_logs.errors",
    "OutputError": "otas_logs.errors",
    "OutputExistsError": "otas_logs.errors",
    "JobFailedError": "otas_logs.errors",
}

# the same names as _EXPORTS (tests/test_api.py checks it), spelled out for linters
__all__ = [
    "AnnotateReport",
    "AnnotateRequest",
    "EncoderSet",
    "EvalRun",
    "Frame",
    "FrameReader",
    "InputLogError",
    "JobFailedError",
    "LabelJob",
    "LogInput",
    "LogResult",
    "LogSummary",
    "MapRequest",
    "ModelLoadError",
    "ModelSetup",
    "Otas2D",
    "OtasError",
    "OutputError",
    "OutputExistsError",
    "PipelineConfigError",
    "PointLabelOptions",
    "Preset",
    "Progress",
    "PromptRequest",
    "PromptSet",
    "Provenance",
    "QueryRequest",
    "ReadReport",
    "ReaderOptions",
    "SampleOptions",
    "ScanReader",
    "SchemaError",
    "UsageError",
    "WeightsSource",
    "__version__",
    "annotate",
    "as_log_input",
    "build_map",
    "compute_features",
    "evaluate",
    "evaluate_map",
    "frame_progress",
    "inspect_log",
    "label_points",
    "load_classes",
    "load_preset",
    "map_provenance",
    "markdown_report",
    "no_progress",
    "preset_names",
    "query_map",
    "read_frames",
    "read_provenance",
    "reprompt",
    "resolve_models",
    "run_label_job",
    "write_features",
    "write_sample_bag",
]


_export, __dir__ = lazy_exports(__name__, _EXPORTS)
# the subpackages whose own names are documented (otas_logs.bench.run_reader_bench, ...)
_SUBPACKAGES = frozenset({"bench", "eval", "frames", "jobs", "models", "sources"})


def __getattr__(name: str) -> Any:
    # the version is the installed distribution's (read on first use, not at import)
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version  # noqa: PLC0415

        try:
            return version("otas-logs")
        except PackageNotFoundError:  # run from a source tree that was never installed
            return "0+unknown"
    if name in _SUBPACKAGES:
        return import_module(f"{__name__}.{name}")
    return _export(name)
