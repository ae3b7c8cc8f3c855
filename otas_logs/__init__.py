"""otas-logs: open-vocabulary semantic annotation of robot logs.

The public API (``docs/python-api.md``) is exported lazily: a name's module is imported when the
name is first used, so ``import otas_logs`` (and the CLI's ``--help`` and ``info``) import no torch.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

# name -> the module that defines it
_EXPORTS = {
    # logs: one file, a rosbag2 folder, or the parts of a split recording
    "LogInput": "otas_logs.sources.log_input",
    "as_log_input": "otas_logs.sources.log_input",
    "inspect_log": "otas_logs.sources.inspect",
    "format_summary": "otas_logs.sources.inspect",
    "LogSummary": "otas_logs.sources.summary",
    "write_sample_bag": "otas_logs.sample",
    "SampleOptions": "otas_logs.sample",
    # frames
    "FrameReader": "otas_logs.frames.reader",
    "read_frames": "otas_logs.frames.reader",
    "same_size_batches": "otas_logs.frames.reader",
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
    "build_encoders": "otas_logs.models.build",
    "build_text_encoder": "otas_logs.models.build",
    "build_refiner": "otas_logs.models.build",
    "WeightsSource": "otas_logs.models.weights",
    "Runtime": "otas_logs.models.runtime",
    "PromptSet": "otas_logs.stages.prompting",
    # OTAS 2D on images
    "Otas2D": "otas_logs.stages.pipeline",
    # jobs
    "AnnotateRequest": "otas_logs.jobs.annotate",
    "AnnotateReport": "otas_logs.jobs.annotate",
    "annotate": "otas_logs.jobs.annotate",
    "PromptRequest": "otas_logs.jobs.reprompt",
    "read_provenance": "otas_logs.formats.provenance",
    "reprompt": "otas_logs.jobs.reprompt",
    "MapRequest": "otas_logs.jobs.map",
    "build_map": "otas_logs.jobs.map",
    "QueryRequest": "otas_logs.jobs.query",
    "map_provenance": "otas_logs.formats.stored_map",
    "query_map": "otas_logs.jobs.query",
    "LabelJob": "otas_logs.jobs.label",
    "run_label_job": "otas_logs.jobs.label",
    "in_process": "otas_logs.jobs.label_backends",
    "ray_tasks": "otas_logs.jobs.label_backends",
    "worker_processes": "otas_logs.jobs.label_backends",
    "LogResult": "otas_logs.jobs.label_log",
    "evaluate": "otas_logs.jobs.evaluate",
    "evaluate_map": "otas_logs.jobs.evaluate",
    "EvalRun": "otas_logs.eval.report",
    "markdown_report": "otas_logs.eval.report",
    # features of one image, evaluation protocols, weights on disk
    "compute_features": "otas_logs.jobs.features",
    "write_features": "otas_logs.jobs.features",
    "read_rgb_image": "otas_logs.jobs.features",
    "orfd_protocol": "otas_logs.eval.datasets",
    "rellis_protocol": "otas_logs.eval.datasets",
    "log_protocol": "otas_logs.eval.datasets",
    "log_classes": "otas_logs.eval.datasets",
    "EvalProtocol": "otas_logs.eval.datasets",
    "check_weights": "otas_logs.models.fetch",
    "fetch_weights": "otas_logs.models.fetch",
    # progress: the factories jobs take (the library's default shows nothing; the CLI's is tqdm)
    "Progress": "otas_logs.progress",
    "no_progress": "otas_logs.progress",
    "frame_progress": "otas_logs.progress",
    # benchmarks (otas-logs bench)
    "run_model_bench": "otas_logs.bench.model_bench",
    "format_bench": "otas_logs.bench.model_bench",
    "run_map_bench": "otas_logs.bench.map_bench",
    "format_map_bench": "otas_logs.bench.map_bench",
    "run_prompt_bench": "otas_logs.bench.prompt_bench",
    "format_prompt_bench": "otas_logs.bench.prompt_bench",
    "run_reader_bench": "otas_logs.bench.reader_bench",
    "write_bench_log": "otas_logs.bench.reader_bench",
    "compare_precisions": "otas_logs.bench.precision_bench",
    "format_precision_bench": "otas_logs.bench.precision_bench",
    "run_bench_suite": "otas_logs.bench.suite",
    "format_suite": "otas_logs.bench.suite",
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
    "EvalProtocol",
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
    "QueryRequest",
    "ReadReport",
    "ReaderOptions",
    "Runtime",
    "SampleOptions",
    "ScanReader",
    "SchemaError",
    "UsageError",
    "WeightsSource",
    "__version__",
    "annotate",
    "as_log_input",
    "build_encoders",
    "build_map",
    "build_refiner",
    "build_text_encoder",
    "check_weights",
    "compare_precisions",
    "compute_features",
    "evaluate",
    "evaluate_map",
    "fetch_weights",
    "format_bench",
    "format_map_bench",
    "format_precision_bench",
    "format_prompt_bench",
    "format_suite",
    "format_summary",
    "frame_progress",
    "in_process",
    "inspect_log",
    "label_points",
    "load_classes",
    "load_preset",
    "log_classes",
    "log_protocol",
    "map_provenance",
    "markdown_report",
    "no_progress",
    "orfd_protocol",
    "preset_names",
    "query_map",
    "ray_tasks",
    "read_frames",
    "read_provenance",
    "read_rgb_image",
    "rellis_protocol",
    "reprompt",
    "resolve_models",
    "run_bench_suite",
    "run_label_job",
    "run_map_bench",
    "run_model_bench",
    "run_prompt_bench",
    "run_reader_bench",
    "same_size_batches",
    "worker_processes",
    "write_bench_log",
    "write_features",
    "write_sample_bag",
]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is not None:
        value = getattr(import_module(module), name)
        globals()[name] = value  # later lookups skip this function
        return value
    # the version is the installed distribution's (read on first use, not at import)
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version  # noqa: PLC0415

        try:
            return version("otas-logs")
        except PackageNotFoundError:  # run from a source tree that was never installed
            return "0+unknown"
    raise AttributeError(f"module 'otas_logs' has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__
