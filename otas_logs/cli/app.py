"""The ``otas-logs`` command line: parse, call the library, map errors to one line and an exit code.

Only click and the error types are imported at start-up; every command imports what it needs
when it runs, so ``--help`` and the log-inspection commands start fast.
"""

from __future__ import annotations

import contextlib
import json
import logging
import signal
import sys
import threading
import traceback
from collections.abc import Iterator, Sequence
from pathlib import Path

import click

from otas_logs import __version__
from otas_logs.cli.eval import eval_command
from otas_logs.cli.flags import as_flags, exit_code
from otas_logs.cli.label import label
from otas_logs.cli.map import bench_map, map_command, query
from otas_logs.cli.models import (
    annotate,
    bench_annotate,
    bench_cameras,
    bench_lidar,
    bench_precision,
    bench_prompt,
    features,
    prompt,
    weights,
)
from otas_logs.cli.options import (
    LOCATION,
    FiniteFloat,
    ModelChoice,
    log_argument,
    log_input_from,
    model_options,
    parse_size,
    reader_options,
)
from otas_logs.cli.tune import tune
from otas_logs.errors import OtasError, UsageError
from otas_logs.frames.options import ReaderOptions
from otas_logs.progress import frame_progress
from otas_logs.storage.staging import release_staged
from otas_logs.storage.urls import Location
from otas_logs.terminal import printable

__all__ = ["cli", "main"]


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="otas-logs")
@click.option("--debug", is_flag=True, help="Show full tracebacks on errors.")
@click.pass_context
def cli(ctx: click.Context, debug: bool) -> None:
    """Open-vocabulary semantic annotation of robot logs (MCAP, ROS 1 .bag, ROS 2 bags)."""
    ctx.obj = {"debug": debug}


@cli.command()
@log_argument
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON instead of a report.")
def info(bag: tuple[Path, ...], as_json: bool) -> None:
    """Summarise a log: format, time span, topics with counts and rates, likely camera topics.

    LOG...: a log, or all parts of one split recording (summarised as one log).

    Example: otas-logs info run.mcap
    """
    from otas_logs.frames.cameras import find_cameras  # noqa: PLC0415
    from otas_logs.frames.lidar_topics import resolve_lidar_topics  # noqa: PLC0415
    from otas_logs.sources.image_probe import probe_images  # noqa: PLC0415
    from otas_logs.sources.inspect import format_summary, inspect_log  # noqa: PLC0415

    log = log_input_from(bag)
    summary = inspect_log(log)
    cameras = find_cameras(summary.topics, probe_images(log, summary.topics))
    lidar = resolve_lidar_topics(log, summary.topics, None)
    clouds = {"lidar": {"labelled": list(lidar.topics), "not_labelled": list(lidar.warnings)}}
    if as_json:
        click.echo(json.dumps({**summary.to_json_dict(), **cameras.to_json(), **clouds}, indent=2))
        for warning in summary.warnings:  # the report carries them; say them where people look
            click.echo(f"warning: {printable(as_flags(warning))}", err=True)
    else:
        click.echo(format_summary(summary))
        click.echo("cameras:")
        click.echo("\n".join(printable(as_flags(line)) for line in cameras.lines()))
        if lidar.topics or lidar.warnings:
            click.echo("lidar (scans annotate and label label from the cameras):")
            lines = [f"  {t}" for t in lidar.topics] + [f"  {w}" for w in lidar.warnings]
            click.echo("\n".join(printable(as_flags(line)) for line in lines))


@cli.command()
@click.argument("out", type=click.Path(path_type=str))
@click.option(
    "--frames", type=click.IntRange(1, 100_000), default=60, show_default=True, help="Camera frames."
)
@click.option("--size", default="640x480", show_default=True, help="Image size WIDTHxHEIGHT.")
@click.option("--compressed", is_flag=True, help="Write JPEG CompressedImage instead of raw rgb8.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the world and the noise.")
@click.option("--rate-hz", type=FiniteFloat(0.5, 120.0), default=10.0, show_default=True, help="Camera rate.")
@click.option(
    "--cameras",
    type=click.IntRange(1, 3),
    default=1,
    show_default=True,
    help="2: also /camera_left, turned 55 degrees left (colour, depth, info, ground truth); "
    "3: and /camera_right.",
)
@click.option(
    "--lidar",
    is_flag=True,
    help="Also a 16-ring spinning LiDAR on /velodyne_points (10 Hz, Velodyne's layout) and each "
    "point's ground-truth class on /ground_truth/velodyne_points.",
)
@click.option("--overwrite", is_flag=True, help="Replace OUT if it exists.")
def sample(
    out: str,
    frames: int,
    size: str,
    compressed: bool,
    seed: int,
    rate_hz: float,
    cameras: int,
    lidar: bool,
    overwrite: bool,
) -> None:
    """Write the built-in sample recording: a rendered outdoor drive with ground truth.

    Example: otas-logs sample sample.mcap --frames 60 --size 640x480
    """
    from otas_logs.sample import SampleOptions, write_sample_bag  # noqa: PLC0415

    width, height = parse_size(size)

    options = SampleOptions(
        frames=frames,
        width=width,
        height=height,
        compressed=compressed,
        seed=seed,
        rate_hz=rate_hz,
        cameras=cameras,
        lidar=lidar,
    )
    with frame_progress(frames, "rendering") as advance:
        report = write_sample_bag(out, options, overwrite=overwrite, on_frame=lambda _i: advance())
    click.echo(
        f"wrote {report.path}: {report.frames} frames, {report.messages} messages, "
        f"{(report.end_ns - report.start_ns) / 1e9:.2f} s of log time"
    )


@cli.command()
@log_argument
@reader_options
@click.option("--jsonl", is_flag=True, help="One JSON object per frame instead of a table.")
def frames(bag: tuple[Path, ...], jsonl: bool, reader_options: ReaderOptions) -> None:
    """List the synchronised frames of a log: stamps, size, valid depth, pose.

    LOG...: a log, or all parts of one split recording, read as one in time order.

    Example: otas-logs frames run.mcap --jsonl
    """
    from otas_logs.frames.reader import FrameReader  # noqa: PLC0415

    reader = FrameReader(log_input_from(bag), reader_options)
    several = len(reader.cameras) > 1
    width = max(len(printable(c.camera)) for c in reader.cameras) if several else 0
    camera_head = f"{'camera':<{width}}  " if several else ""
    if not jsonl:
        click.echo(
            f"{camera_head}{'stamp_ns':>20}  {'depth dt ms':>11}  {'size':>9}  {'depth':>6}  position (world)"
        )
    for frame in reader:
        pose = frame.world_from_camera
        if jsonl:
            record = {
                "camera": frame.camera,
                "rgb_topic": frame.topics.rgb,
                "stamp_ns": frame.stamp_ns,
                "rgb_stamp_ns": frame.stamp_ns,  # the colour stamp is the frame's
                "depth_stamp_ns": frame.depth_stamp_ns,
                "info_stamp_ns": frame.info_stamp_ns,
                "width": frame.intrinsics.width,
                "height": frame.intrinsics.height,
                "valid_depth_fraction": round(frame.valid_depth_fraction, 6),
                "world_from_camera": None if pose is None else [float(x) for x in pose.reshape(-1)],
            }
            click.echo(json.dumps(record))
            continue
        dt = "-" if frame.depth_stamp_ns is None else f"{(frame.depth_stamp_ns - frame.stamp_ns) / 1e6:+.2f}"
        where = "-" if pose is None else " ".join(f"{x:8.3f}" for x in pose[:3, 3])
        size = f"{frame.intrinsics.width}x{frame.intrinsics.height}"
        camera = f"{printable(frame.camera):<{width}}  " if several else ""
        click.echo(
            f"{camera}{frame.stamp_ns:>20}  {dt:>11}  {size:>9}  {frame.valid_depth_fraction:6.1%}  {where}"
        )
    for warning in reader.report.warnings:
        click.echo(f"warning: {printable(as_flags(warning))}", err=True)
    topics = "; ".join(
        (f"{c.camera}: " if several else "") + f"rgb {c.rgb}, depth {c.depth or '-'}, info {c.camera_info}"
        for c in reader.cameras
    )
    click.echo(f"{as_flags(reader.report.describe())} ({printable(topics)})", err=True)


@cli.group(invoke_without_command=True)
@model_options
@click.option("--size", "model_size", default="1280x720", show_default=True, help="Frame size WIDTHxHEIGHT.")
@click.option("--frames", "model_frames", type=click.IntRange(1, 100_000), default=8, show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
@click.pass_context
def bench(ctx: click.Context, model_size: str, model_frames: int, as_json: bool, models: ModelChoice) -> None:
    """Benchmarks (speed and memory targets are measured here, not in tests).

    Without a subcommand: OTAS 2D per-stage time, frames/s and peak memory for a preset.

    Example: otas-logs bench --preset small --weights random --device cpu --size 1280x720
    """
    if ctx.invoked_subcommand is not None:
        _refuse_group_options(ctx, ctx.invoked_subcommand)
        return
    from otas_logs.bench.model_bench import format_bench, run_model_bench  # noqa: PLC0415

    width, height = parse_size(model_size)
    setup = models.setup()
    result = run_model_bench(
        setup.preset, setup.weights, setup.runtime, width=width, height=height, frames=model_frames
    )
    click.echo(json.dumps(result.to_json_dict(), indent=2) if as_json else format_bench(result))


def _refuse_group_options(ctx: click.Context, subcommand: str) -> None:
    """The group's options configure the model benchmark only; a subcommand would silently drop them."""
    given = [
        param.opts[0]
        for param in ctx.command.params
        if param.name is not None
        and ctx.get_parameter_source(param.name) is not click.core.ParameterSource.DEFAULT
    ]
    if given:
        raise UsageError(
            f"bench {' '.join(given)}: options of the model benchmark, not of 'bench {subcommand}'; "
            f"give them after '{subcommand}' (see otas-logs bench {subcommand} --help)"
        )


@bench.command("reader")
@click.option("--frames", type=click.IntRange(8, 1_000_000), default=200, show_default=True)
@click.option("--size", default="1280x720", show_default=True, help="Image size WIDTHxHEIGHT.")
@click.option("--dir", "work_dir", type=click.Path(path_type=str), default="out/bench", show_default=True)
@click.option("--formats", type=click.Choice(["raw", "jpeg", "both"]), default="both", show_default=True)
@click.option(
    "--rate-hz", type=FiniteFloat(0.01, 120.0), default=10.0, show_default=True,
    help="Camera rate (TF stays at 50 Hz): 1 with --frames 3600 is an hour with sparse images.",
)  # fmt: skip
def bench_reader(frames: int, size: str, work_dir: str, formats: str, rate_hz: float) -> None:
    """Frame assembly vs bare MCAP iteration + image decode: frames/s, MB/s, peak RSS.

    Example: otas-logs bench reader --frames 200 --size 1280x720
    """
    from pathlib import Path  # noqa: PLC0415

    from otas_logs.bench.reader_bench import run_reader_bench, write_bench_log  # noqa: PLC0415

    width, height = parse_size(size)
    kinds = ["raw", "jpeg"] if formats == "both" else [formats]
    click.echo(
        f"{'log':>6} {'MB':>8} {'what':>9} {'frames':>7} {'s':>7} {'frames/s':>9} {'MB/s':>8} "
        f"{'peak RSS MB':>12}"
    )
    for kind in kinds:
        path = Path(work_dir) / f"bench_{kind}_{width}x{height}_{frames}_{rate_hz:g}hz.mcap"
        if not path.exists():
            write_bench_log(
                path, frames=frames, width=width, height=height, compressed=kind == "jpeg", rate_hz=rate_hz
            )
        baseline, reader = run_reader_bench(path)
        for r in (baseline, reader):
            click.echo(
                f"{kind:>6} {r.file_mb:8.0f} {r.kind:>9} {r.frames:7d} {r.seconds:7.2f} "
                f"{r.frames_per_s:9.1f} {r.mb_per_s:8.0f} {r.peak_rss_mb:12.0f}"
            )
        click.echo(f"{kind:>6} reader / baseline time: {reader.seconds / baseline.seconds:.2f}x")


@bench.command("storage")
@click.argument("url", type=LOCATION)
@click.option(
    "--local", type=click.Path(path_type=Path, exists=True, dir_okay=False), help="The same log on disk."
)
@click.option("--slice", "slice_fraction", type=FiniteFloat(0.001, 1.0), default=0.1, show_default=True)
def bench_storage(url: Location, local: Path | None, slice_fraction: float) -> None:
    """A log in object storage: requests and bytes fetched by info, a time slice and a full read.

    Example: otas-logs bench storage s3://bucket/drive.mcap --local drive.mcap
    """
    from otas_logs.bench.storage_bench import format_storage_bench, run_storage_bench  # noqa: PLC0415
    from otas_logs.storage.urls import ObjectUrl  # noqa: PLC0415

    if not isinstance(url, ObjectUrl):
        raise UsageError(f"{url}: bench storage measures a log in object storage (an s3:// or gs:// URL)")
    click.echo(format_storage_bench(run_storage_bench(url, local, slice_fraction=slice_fraction)))


@bench.command("all")
@click.option("--device", type=click.Choice(["auto", "cpu", "cuda"]), default="auto", show_default=True)
@click.option("--quick", is_flag=True, help="A tiny version (about a minute on a 2-core CPU).")
@click.option("--json", "as_json", is_flag=True, help="Print the rows as JSON instead of a table.")
def bench_all(device: str, quick: bool, as_json: bool) -> None:
    """Every benchmark (2D presets, map, annotate end to end) with random weights, in one table.

    Example: otas-logs bench all --device cuda
    """
    from otas_logs.bench.suite import SuiteRow, format_suite, run_bench_suite  # noqa: PLC0415

    def progress(row: SuiteRow) -> None:
        click.echo(f"bench all: {format_suite([row]).splitlines()[1]}", err=True)

    rows = run_bench_suite(device=device, quick=quick, progress=progress)
    click.echo(json.dumps([r.to_json_dict() for r in rows], indent=2) if as_json else format_suite(rows))


for _command in (features, weights, annotate, prompt, map_command, query, label, eval_command, tune):
    cli.add_command(_command)
bench.add_command(bench_prompt, "prompt")
bench.add_command(bench_precision, "precision")
bench.add_command(bench_annotate, "annotate")
bench.add_command(bench_cameras, "cameras")
bench.add_command(bench_lidar, "lidar")
bench.add_command(bench_map, "map")


class Terminated(BaseException):
    """SIGTERM or SIGHUP, raised in the main thread so that cleanups run as they do for Ctrl-C.

    A BaseException, like KeyboardInterrupt, so that no ``except Exception`` swallows it."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


_TERMINATING = tuple(getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name))


def _raise_terminated(signum: int, _frame: object) -> None:
    for other in _TERMINATING:  # a repeated signal must not cut the cleanup short (SIGKILL still can)
        signal.signal(other, signal.SIG_IGN)
    raise Terminated(signum)


@contextlib.contextmanager
def _signals_as_exceptions() -> Iterator[None]:
    """SIGTERM / SIGHUP raise :class:`Terminated`; SIGXFSZ is ignored, so that a file-size limit is
    an EFBIG error naming the output instead of a core dump. Restored afterwards."""
    if threading.current_thread() is not threading.main_thread():  # only it may set handlers
        yield
        return
    previous = {signum: signal.signal(signum, _raise_terminated) for signum in _TERMINATING}
    if hasattr(signal, "SIGXFSZ"):
        previous[signal.SIGXFSZ] = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _termination_behind(err: BaseException) -> BaseException:
    """The :class:`Terminated` that ``err`` replaced, if any, else ``err``: code the signal's
    exception unwinds through can raise another error on the way, e.g. ``RuntimeError: release
    unlocked lock`` when it landed in ``threading``'s own locking as a thread started; the run
    still ends as terminated, with 128 + N."""
    seen: set[int] = set()
    cause: BaseException | None = err
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, Terminated):
            return cause
        seen.add(id(cause))
        cause = cause.__cause__ or cause.__context__
    return err


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (0 ok, 1 runtime failure, 2 usage error, 128 + N for
    signal N: 130 Ctrl-C, 143 SIGTERM, 129 SIGHUP)."""
    args = list(sys.argv[1:] if argv is None else argv) or ["--help"]
    try:
        with _signals_as_exceptions(), _library_messages(), _staged_copies_removed():
            cli.main(args=args, prog_name="otas-logs", standalone_mode=False)
    except click.exceptions.Exit as err:
        return err.exit_code
    except (Exception, KeyboardInterrupt, Terminated, click.exceptions.Abort) as err:
        code, message = _describe(_termination_behind(err))
        if "--debug" in args and not isinstance(err, click.ClickException):
            traceback.print_exc()
        click.echo(f"error: {printable(message)}", err=True)  # one line, whatever a file name holds
        return code
    return 0


@contextlib.contextmanager
def _staged_copies_removed() -> Iterator[None]:
    """Remote ROS bags copied for the command are removed when it ends, however it ends."""
    try:
        yield
    finally:
        release_staged()


class _StderrLines(logging.Handler):
    """The library's log records as the CLI's lines: ``warning: ...`` for warnings, plain otherwise."""

    def emit(self, record: logging.LogRecord) -> None:
        prefix = "warning: " if record.levelno >= logging.WARNING else ""
        click.echo(f"{prefix}{printable(as_flags(record.getMessage()))}", err=True)


@contextlib.contextmanager
def _library_messages() -> Iterator[None]:
    """Show the library's messages (``logging`` under ``otas_logs``) while a command runs."""
    logger, handler = logging.getLogger("otas_logs"), _StderrLines(logging.INFO)
    level, propagate = logger.level, logger.propagate
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    logger.propagate = False  # shown once, here, not again by a root handler
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
        logger.propagate = propagate


def _describe(err: BaseException) -> tuple[int, str]:
    """Exit code and one-line message for an error that ended a command."""
    if isinstance(err, OtasError):
        return exit_code(err), as_flags(str(err))
    if isinstance(err, click.ClickException):
        return err.exit_code, err.format_message()
    if isinstance(err, (KeyboardInterrupt, click.exceptions.Abort)):
        return 130, "interrupted"
    if isinstance(err, Terminated):
        return 128 + err.signum, f"terminated by {signal.Signals(err.signum).name}"
    if isinstance(err, OSError) and err.filename is not None:  # a file the library did not expect
        return 1, f"{err.filename}: {err.strerror or err}"
    return 1, f"internal error: {type(err).__name__}: {err} (rerun with --debug for a traceback)"
