"""Options shared by CLI commands: frame selection (reader), models, sizes.

Only click is imported at start-up; each helper imports the library when a command runs.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from otas_logs.errors import UsageError
from otas_logs.frames.options import ReaderOptions
from otas_logs.sources.log_input import as_log_input
from otas_logs.storage.urls import Location, ObjectUrl, as_location
from otas_logs.writers.atomic import check_job_outputs

if TYPE_CHECKING:
    from otas_logs.formats.provenance import Provenance
    from otas_logs.jobs.setup import ModelSetup
    from otas_logs.sources.log_input import LogInput
    from otas_logs.stages.prompting import PromptSet

__all__ = [
    "LOCATION",
    "FiniteFloat",
    "LidarChoice",
    "LocationType",
    "ModelChoice",
    "OutputChoice",
    "PromptChoice",
    "bench_dir_option",
    "check_outputs",
    "lidar_options",
    "log_argument",
    "log_input_from",
    "model_options",
    "output_options",
    "parse_size",
    "prompt_options",
    "reader_options",
    "viewer_command",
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


class LocationType(click.ParamType):
    """A local path, or an ``s3://``, ``gs://`` or ``http(s)://`` URL (an :class:`ObjectUrl`)."""

    name = "path or URL"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Location:
        try:
            return as_location(value if isinstance(value, (Path, ObjectUrl)) else str(value))
        except UsageError as err:
            self.fail(str(err), param, ctx)


LOCATION = LocationType()


def viewer_command(output: Location) -> str:
    """How to open ``output`` in the Rerun viewer: it reads files (and http URLs), not buckets."""
    if isinstance(output, ObjectUrl) and output.protocol not in ("http", "https"):
        return f"rerun FILE (a download of {output})"
    return f"rerun {output}"


def log_argument(command: Callable[..., None]) -> Callable[..., None]:
    """``LOG...``: a log, or every part of one split recording (read as one log, in time order)."""
    return click.argument("bag", metavar="LOG...", nargs=-1, required=True, type=LOCATION)(command)


def log_input_from(parts: tuple[Location, ...]) -> LogInput:
    """The log the command reads: every part exists and all share a format (checked before any
    model loads)."""

    return as_log_input(parts)


def check_outputs(
    inputs: Sequence[Location],
    outputs: Sequence[Location | None],
    *,
    overwrite: bool,
    config: Sequence[object] = (),
    what: str = "input log",
) -> None:
    """Before any model loads: no output may be an input (``inputs``, or a --preset / --classes
    file among ``config``) or another output, nor exist unless --overwrite."""

    check_job_outputs(list(inputs), outputs, overwrite=overwrite, what=what)
    files = [Path(str(c)) for c in config if c and Path(str(c)).is_file()]  # a preset name is no file
    check_job_outputs(files, outputs, overwrite=overwrite, what="preset or classes file")


def _grouped(
    name: str, options: Sequence[Callable[[Any], Any]], build: Callable[[dict[str, Any]], object]
) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """A decorator adding ``options`` to a command, which receives them as one typed argument
    ``name`` (``build`` of the options' values by parameter name) instead of one each."""

    def decorate(command: Callable[..., None]) -> Callable[..., None]:
        @functools.wraps(command)
        def run(*args: Any, **kwargs: Any) -> None:
            values = {key: kwargs.pop(key) for key in keys}
            command(*args, **kwargs, **{name: build(values)})

        before = len(getattr(run, "__click_params__", []))
        for option in reversed(options):
            option(run)
        keys = [param.name for param in run.__click_params__[before:]]  # type: ignore[attr-defined]
        return run

    return decorate


def _reader_options_list() -> list[Callable[[Any], Any]]:
    finite = FiniteFloat()
    return [
        click.option(
            "--camera",
            help="Camera to read by the name `info` prints, or 'all' (every camera).",
        ),
        click.option(
            "--rgb",
            "rgb_topic",
            multiple=True,
            help="Colour image topic (default: auto-detect); repeated: the cameras of those topics.",
        ),
        click.option("--depth", "depth_topic", help="Depth image topic (default: auto-detect; '' for none)."),
        click.option("--camera-info", "camera_info_topic", help="Camera info topic of the colour camera."),
        click.option(
            "--pose-topic", help="PoseStamped/PoseWithCovarianceStamped/TransformStamped/Odometry topic."
        ),
        click.option("--pose-child-frame", help="Frame a PoseStamped topic positions (default: the camera)."),
        click.option("--world-frame", help="World frame of the poses (default: the TF root)."),
        click.option(
            "--camera-frame",
            help="The colour camera's optical frame (default: its images' frame_id; for an empty one).",
        ),
        click.option("--no-pose", is_flag=True, help="Do not resolve camera poses."),
        click.option(
            "--slop-ms", type=finite, help="Colour-depth stamp tolerance (default: half a colour period)."
        ),
        click.option("--max-depth-m", type=finite, help="Depth beyond this becomes invalid (NaN)."),
        click.option("--tf-tolerance-ms", type=finite, default=0.0, help="Allowed TF extrapolation."),
        click.option("--undistort", is_flag=True, help="Undistort colour and depth when D is non-zero."),
        click.option(
            "--clock",
            type=click.Choice(["auto", "header", "log"]),
            default="auto",
            show_default=True,
            help="Synchronise on header stamps or log times (auto: log time if the stamps repeat or are 0).",
        ),
        click.option(
            "--start", "start_s", type=finite, help="Log time: seconds from the log start (or epoch seconds)."
        ),
        click.option(
            "--end", "end_s", type=finite, help="Log time: seconds from the log start (or epoch seconds)."
        ),
        click.option("--stride", type=int, default=1, show_default=True, help="Keep every Nth frame."),
        click.option("--max-frames", type=int, help="Stop after N frames."),
        click.option("--min-translation-m", type=finite, default=0.0, help="Keyframes: minimum motion."),
        click.option("--min-rotation-deg", type=finite, default=0.0, help="Keyframes: minimum rotation."),
    ]


def _reader_from(values: dict[str, Any]) -> ReaderOptions:
    rgb = tuple(values.pop("rgb_topic") or ())
    # several: the cameras of those streams, read together (never one kept silently)
    values["rgb_topic"] = rgb[0] if len(rgb) == 1 else None
    values["rgb_topics"] = rgb if len(rgb) > 1 else ()
    values["with_pose"] = not values.pop("no_pose")
    return ReaderOptions(**values)


# the topic, pose and selection options of every command that reads frames: ``reader_options``
reader_options = _grouped("reader_options", _reader_options_list(), _reader_from)


@dataclass(frozen=True)
class ModelChoice:
    """The model options as given: ``--preset`` (None: the input's, else small), ``--set``,
    ``--no-refine``, ``--weights`` (None: the input's, else hub), ``--device``."""

    preset: str | None = None
    overrides: tuple[str, ...] = ()
    refine: bool = True
    weights: str | None = None
    device: str = "auto"

    def or_preset(self, default: str) -> ModelChoice:
        """These options with ``default`` as the preset when none was given."""
        return replace(self, preset=self.preset or default)

    def setup(
        self, extra_overrides: tuple[str, ...] = (), *, made_with: Provenance | None = None
    ) -> ModelSetup:
        """The preset, weights and runtime they name; without --preset and --weights, those that
        made ``made_with`` (see :func:`otas_logs.jobs.setup.resolve_models`)."""
        from otas_logs.jobs.setup import resolve_models  # noqa: PLC0415  # loads torch

        return resolve_models(
            None if self.preset is None else (self.preset or "small"),
            overrides=self.overrides + extra_overrides,
            refine=self.refine,
            weights=self.weights,
            device=self.device,
            made_with=made_with,
        )

    def arguments(self) -> tuple[str, ...]:
        """The options as given, as arguments for another otas-logs command (a benchmark's runs)."""
        out: list[str] = ["--preset", self.preset] if self.preset else []
        for override in self.overrides:
            out += ["--set", override]
        if not self.refine:
            out.append("--no-refine")
        if self.weights:
            out += ["--weights", self.weights]
        return (*out, "--device", self.device)


def _model_options_list() -> list[Callable[[Any], Any]]:
    return [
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
            "only), or auto (hub if cached or reachable, else random). prompt, tune and query: the "
            "input's random or hub weights unless given; an input made with DIR needs --weights DIR.",
        ),
        click.option("--device", default="auto", show_default=True, help="auto, cpu, cuda or cuda:N."),
    ]


def _models_from(values: dict[str, Any]) -> ModelChoice:
    return ModelChoice(
        preset=values["preset"],
        overrides=tuple(values["overrides"]),
        refine=not values["no_refine"],
        weights=values["weights_text"],
        device=values["device"],
    )


# --preset, --set, --no-refine, --weights, --device of every command that runs models: ``models``
model_options = _grouped("models", _model_options_list(), _models_from)


def bench_dir_option(what: str) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """--dir: where a benchmark writes ``what``, deleted when it is done."""
    return click.option(
        "--dir",
        "work_dir",
        type=click.Path(path_type=Path),
        default="out/bench",
        show_default=True,
        help=f"Where {what} written (and deleted).",
    )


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


@dataclass(frozen=True)
class OutputChoice:
    """-o/--out (the output MCAP), --rrd (also a Rerun recording) and --overwrite as given."""

    out: Path
    rrd: Path | None = None
    overwrite: bool = False

    @property
    def paths(self) -> list[Path | None]:
        return [self.out, self.rrd]


def output_options(out_help: str, rrd_help: str) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """-o/--out, --rrd and --overwrite of a command that writes an MCAP and a recording:
    ``outputs: OutputChoice``."""
    return _grouped(
        "outputs",
        [
            click.option("-o", "--out", required=True, type=LOCATION, help=out_help),
            click.option("--rrd", type=LOCATION, help=rrd_help),
            click.option("--overwrite", is_flag=True, help="Replace existing outputs."),
        ],
        lambda v: OutputChoice(v["out"], v["rrd"], v["overwrite"]),
    )


@dataclass(frozen=True)
class PromptChoice:
    """--prompt (one class), --negative (replacing the shared negatives) and --classes (a TOML
    file of named classes) as given."""

    positive: tuple[str, ...] = ()
    negative: tuple[str, ...] = ()
    classes: str | None = None

    def prompts(self, setup: ModelSetup) -> PromptSet | None:
        """The run's prompts over the preset's own; None: nothing to prompt."""
        return setup.prompts(self.positive, self.negative, self.classes)


# --prompt, --negative and --classes of the commands that take prompts: ``prompt: PromptChoice``
prompt_options = _grouped(
    "prompt",
    [
        click.option("--prompt", "positive", multiple=True, help="Positive prompt (repeatable)."),
        click.option(
            "--negative", multiple=True, help="Negative prompt (repeatable; shared by all classes)."
        ),
        click.option("--classes", "classes_path", help="TOML file of named classes (multi-class labels)."),
    ],
    lambda v: PromptChoice(tuple(v["positive"]), tuple(v["negative"]), v["classes_path"]),
)


@dataclass(frozen=True)
class LidarChoice:
    """The scans to label: ``topics`` None every point cloud, () none; ``max_gap_ms``: the
    largest gap to a camera frame a scan is labelled from."""

    topics: tuple[str, ...] | None = None
    max_gap_ms: float = 75.0


def _lidar_from(values: dict[str, Any]) -> LidarChoice:
    topics = tuple(values["lidar_topics"])
    if values["no_lidar"] and topics:
        raise click.UsageError("--no-lidar and --lidar exclude each other")
    return LidarChoice(() if values["no_lidar"] else (topics or None), float(values["lidar_max_gap_ms"]))


# --lidar, --no-lidar and --lidar-max-gap-ms of the commands that label scans: ``lidar: LidarChoice``
lidar_options = _grouped(
    "lidar",
    [
        click.option(
            "--lidar",
            "lidar_topics",
            multiple=True,
            help="Point cloud topic to label from the cameras (repeatable; default: every point cloud "
            "without a 'label' field).",
        ),
        click.option("--no-lidar", is_flag=True, help="Label no LiDAR scan."),
        click.option(
            "--lidar-max-gap-ms",
            type=FiniteFloat(0.0, 10_000.0),
            default=75.0,
            show_default=True,
            help="A scan is labelled from camera frames at most this far from its stamp.",
        ),
    ],
    _lidar_from,
)
