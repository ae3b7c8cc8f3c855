"""Options shared by CLI commands: frame selection (reader), models, sizes.

Only click is imported at start-up; each helper imports the library when a command runs.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from otas_logs.errors import UsageError

if TYPE_CHECKING:
    from otas_logs.config.preset import Preset
    from otas_logs.frames import ReaderOptions
    from otas_logs.models.runtime import Runtime
    from otas_logs.models.weights import WeightsSource
    from otas_logs.sources.log_input import LogInput
    from otas_logs.stages.prompting import PromptSet

__all__ = [
    "FiniteFloat",
    "ModelSetup",
    "check_outputs",
    "log_argument",
    "log_input_from",
    "model_options",
    "model_setup",
    "parse_size",
    "prompt_options",
    "prompt_set",
    "reader_options",
    "reader_options_from",
    "window_option",
    "window_override",
]


class FiniteFloat(click.FloatRange):
    """A float option, optionally in a range, that refuses nan and inf (click's FloatRange accepts
    nan: every comparison with it is false)."""

    name = "float"

    def _describe_range(self) -> str:
        return "" if self.min is None and self.max is None else super()._describe_range()

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        number = super().convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return number


def parse_size(value: str) -> tuple[int, int]:
    try:
        width, height = (int(part) for part in value.lower().split("x"))
    except ValueError:
        raise UsageError(f"--size {value!r}: expected WIDTHxHEIGHT, e.g. 640x480") from None
    if not (16 <= width <= 8192 and 16 <= height <= 8192):
        raise UsageError(f"--size {value!r}: width and height must be between 16 and 8192 pixels")
    return width, height


def log_argument(command: Callable[..., None]) -> Callable[..., None]:
    """``LOG...``: a log, or every part of one split recording (read as one log, in time order)."""
    return click.argument("bag", metavar="LOG...", nargs=-1, required=True, type=click.Path(path_type=Path))(
        command
    )


def log_input_from(parts: tuple[Path, ...]) -> LogInput:
    """The log the command reads: every part exists and all share a format (checked before any
    model loads)."""
    from otas_logs.sources.log_input import as_log_input  # noqa: PLC0415

    return as_log_input(parts)


def check_outputs(
    inputs: Sequence[Path],
    outputs: Sequence[Path | None],
    *,
    overwrite: bool,
    config: Sequence[object] = (),
    what: str = "input log",
) -> None:
    """Before any model loads: no output may be an input (``inputs``, or a --preset / --classes
    file among ``config``) or another output, nor exist unless --overwrite."""
    from otas_logs.sinks.atomic import check_job_outputs  # noqa: PLC0415

    named = [p for p in outputs if p is not None]
    check_job_outputs(list(inputs), named, overwrite=overwrite, what=what)
    files = [Path(str(c)) for c in config if c and Path(str(c)).is_file()]  # a preset name is no file
    check_job_outputs(files, named, overwrite=overwrite, what="preset or classes file")


def reader_options(command: Callable[..., None]) -> Callable[..., None]:
    """The topic, pose and selection options shared by every command that reads frames."""
    finite = FiniteFloat()
    options = [
        click.option("--rgb", "rgb_topic", help="Colour image topic (default: auto-detect)."),
        click.option("--depth", "depth_topic", help="Depth image topic (default: auto-detect; '' for none)."),
        click.option("--camera-info", "camera_info_topic", help="Camera info topic of the colour camera."),
        click.option(
            "--pose-topic", help="PoseStamped/PoseWithCovarianceStamped/TransformStamped/Odometry topic."
        ),
        click.option("--pose-child-frame", help="Frame a PoseStamped topic positions (default: the camera)."),
        click.option("--world-frame", help="World frame of the poses (default: the TF root)."),
        click.option("--no-pose", is_flag=True, help="Do not resolve camera poses."),
        click.option(
            "--slop-ms", type=finite, help="Colour-depth stamp tolerance (default: half a colour period)."
        ),
        click.option("--max-depth-m", type=finite, help="Depth beyond this becomes invalid (NaN)."),
        click.option("--tf-tolerance-ms", type=finite, default=0.0, help="Allowed TF extrapolation."),
        click.option("--undistort", is_flag=True, help="Undistort colour and depth when D is non-zero."),
        click.option(
            "--start", "start_s", type=finite, help="Seconds from the log start (or absolute epoch seconds)."
        ),
        click.option(
            "--end", "end_s", type=finite, help="Seconds from the log start (or absolute epoch seconds)."
        ),
        click.option("--stride", type=int, default=1, show_default=True, help="Keep every Nth frame."),
        click.option("--max-frames", type=int, help="Stop after N frames."),
        click.option("--min-translation-m", type=finite, default=0.0, help="Keyframes: minimum motion."),
        click.option("--min-rotation-deg", type=finite, default=0.0, help="Keyframes: minimum rotation."),
    ]
    for option in reversed(options):
        command = option(command)
    return command


def reader_options_from(params: dict[str, object]) -> ReaderOptions:
    from otas_logs.frames import ReaderOptions  # noqa: PLC0415

    names = {f for f in ReaderOptions.__dataclass_fields__}
    values: dict[str, Any] = {k: v for k, v in params.items() if k in names}  # click checked their types
    values["with_pose"] = not params.get("no_pose", False)
    return ReaderOptions(**values)


def model_options(command: Callable[..., None]) -> Callable[..., None]:
    """--preset, --set, --no-refine, --weights, --device: shared by every command that runs models."""
    options = [
        click.option(
            "--preset",
            help="Preset name or .toml file (default: small; map: spatial; eval: the format's; "
            "prompt and query: the input's).",
        ),
        click.option(
            "--set",
            "overrides",
            multiple=True,
            metavar="KEY=VALUE",
            help="Override a preset field, e.g. alignment.clusters=8 (repeatable).",
        ),
        click.option("--no-refine", is_flag=True, help="Drop the preset's SAM 2.1 refiner."),
        click.option(
            "--weights",
            "weights_text",
            help="hub (library caches; the default), DIR (checkpoint files), random (seeded, checks "
            "only), or auto (hub if cached or reachable, else random). prompt and query: the weights "
            "that made the input, unless given.",
        ),
        click.option("--device", default="auto", show_default=True, help="auto, cpu, cuda or cuda:N."),
    ]
    for option in reversed(options):
        command = option(command)
    return command


@dataclass(frozen=True)
class ModelSetup:
    """The preset, weights source and runtime a model command's options name."""

    preset: Preset
    weights: WeightsSource
    runtime: Runtime


def model_setup(
    params: dict[str, object],
    extra_overrides: tuple[str, ...] = (),
    *,
    default_preset: tuple[str, dict] | None = None,  # (where from, table) used when --preset is absent
    made_with: tuple[Path, Mapping[str, Any]] | None = None,  # an input and its provenance
) -> ModelSetup:
    """The preset, weights and runtime of a model command; with ``made_with``, the weights that
    made that input unless --weights is given (see :func:`otas_logs.models.weights.stored_weights`)."""
    from otas_logs.config.preset import load_preset, preset_from_table  # noqa: PLC0415
    from otas_logs.models.runtime import Runtime, resolve_device  # noqa: PLC0415
    from otas_logs.models.weights import parse_weights  # noqa: PLC0415

    given = params["overrides"]
    assert isinstance(given, tuple), "click passes a multiple option as a tuple"
    overrides = (*given, *extra_overrides)
    refine = not params["no_refine"]
    if params["preset"] is None and default_preset is not None:
        preset = preset_from_table(default_preset[1], overrides, source=default_preset[0], refine=refine)
    else:
        preset = load_preset(str(params["preset"] or "small"), overrides, refine=refine)
    from otas_logs.models.catalog import models_for  # noqa: PLC0415

    e = preset.encoders
    if params["weights_text"] is None and made_with is not None:
        from otas_logs.models.weights import stored_weights  # noqa: PLC0415

        text_and_refiner = models_for(e.vision, e.language, preset.refine.refiner)[1:]
        weights_source = stored_weights(made_with[1], made_with[0], text_and_refiner)
    else:
        weights_source = parse_weights(str(params["weights_text"] or "hub"))
    if weights_source.kind == "auto":
        from otas_logs.models.weights import resolve_auto  # noqa: PLC0415

        weights_source = resolve_auto(weights_source, models_for(e.vision, e.language, preset.refine.refiner))
    device_text = str(params["device"])
    if device_text == "auto":
        import torch  # noqa: PLC0415

        device_text = "cuda" if torch.cuda.is_available() else "cpu"
    return ModelSetup(preset, weights_source, Runtime(resolve_device(device_text), preset.runtime.precision))


def window_option(command: Callable[..., None]) -> Callable[..., None]:
    """--window N: keyframes clustered together by OTAS Spatial (the preset's spatial.window)."""
    return click.option(
        "--window",
        type=click.IntRange(1, 100_000),
        help="Keyframes clustered together, for bounded memory (default: the preset's; spatial: all).",
    )(command)


def window_override(window: int | None) -> tuple[str, ...]:
    """The ``--set`` override a --window value stands for."""
    return () if window is None else (f"spatial.window={window}",)


def prompt_options(command: Callable[..., None]) -> Callable[..., None]:
    """--prompt, --negative and --classes, for the commands that take prompts (see prompt_set)."""
    options = [
        click.option("--prompt", "positive", multiple=True, help="Positive prompt (repeatable)."),
        click.option(
            "--negative", multiple=True, help="Negative prompt (repeatable; shared by all classes)."
        ),
        click.option("--classes", "classes_path", help="TOML file of named classes (multi-class labels)."),
    ]
    for option in reversed(options):
        command = option(command)
    return command


def prompt_set(
    setup: ModelSetup, positive: tuple[str, ...], negative: tuple[str, ...], classes_path: str | None
) -> PromptSet | None:
    """The prompts of a command's --prompt / --negative / --classes options over the preset's."""
    from otas_logs.config.classes import load_classes  # noqa: PLC0415
    from otas_logs.stages.prompting import PromptSet  # noqa: PLC0415

    if positive and classes_path:
        raise UsageError("--prompt and --classes exclude each other: one positive set, or named classes")
    classes = load_classes(classes_path) if classes_path else None
    prompts = PromptSet.from_config(
        setup.preset.prompts, positive=positive, negative=negative, classes_file=classes
    )
    if prompts is None and negative:
        raise UsageError("--negative needs positive prompts: add --prompt TEXT or --classes FILE")
    return prompts
