"""CLI commands that run models: ``features``, ``annotate``, ``prompt``, and ``weights``.

Like ``cli.py`` this imports only click at start-up; the model libraries load when a command runs.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import click

from otas_logs.cli.flags import as_flags
from otas_logs.cli.options import (
    LOCATION,
    LidarChoice,
    ModelChoice,
    OutputChoice,
    PromptChoice,
    bench_dir_option,
    check_outputs,
    lidar_options,
    log_argument,
    log_input_from,
    model_options,
    output_options,
    parse_size,
    prompt_options,
    reader_options,
    viewer_command,
)
from otas_logs.errors import ModelLoadError, UsageError
from otas_logs.frames.options import ReaderOptions
from otas_logs.storage.objects import exists
from otas_logs.terminal import printable

if TYPE_CHECKING:
    from otas_logs.config.preset import Precision
    from otas_logs.models.build import EncoderSet

__all__ = [
    "annotate",
    "bench_annotate",
    "bench_cameras",
    "bench_lidar",
    "bench_precision",
    "bench_prompt",
    "features",
    "prompt",
    "weights",
]


@click.command()
@click.argument("image", type=click.Path(path_type=str))
@click.option("-o", "--out", required=True, type=click.Path(path_type=str), help="Output .npz file.")
@model_options
@click.option(
    "--prompt", "positive", multiple=True, help="Positive prompt (repeatable; replaces the preset's)."
)
@click.option("--negative", multiple=True, help="Negative prompt (repeatable; replaces the preset's).")
@click.option(
    "--clip-normalization",
    type=click.Choice(["clip", "imagenet"]),
    help="CLIP input statistics (default: the preset's; imagenet in every paper preset, as the reference).",
)
@click.option("--overwrite", is_flag=True, help="Replace OUT if it exists.")
def features(
    image: str,
    out: str,
    positive: tuple[str, ...],
    negative: tuple[str, ...],
    clip_normalization: str | None,
    overwrite: bool,
    models: ModelChoice,
) -> None:
    """Run the OTAS stages on one image and save the intermediate arrays as .npz.

    Example: otas-logs features frame.png --prompt road --negative sky -o frame.npz
    """
    from otas_logs.jobs.features import compute_features, describe, write_features  # noqa: PLC0415
    from otas_logs.sources.images import read_rgb_image  # noqa: PLC0415

    config = [models.preset]
    check_outputs([Path(image)], [Path(out)], overwrite=overwrite, config=config, what="input image")
    extra = (f"encoders.clip_normalization={clip_normalization}",) if clip_normalization else ()
    setup = models.setup(extra)
    rgb = read_rgb_image(image)
    prompts = setup.prompts(positive, negative)
    encoders = setup.build()
    result = compute_features(rgb, setup.preset, encoders, prompts, source=str(image))
    write_features(result, out, overwrite=overwrite)
    for line in describe(result):
        click.echo(line)
    if prompts is None:
        click.echo("no prompts: text is empty and no similarity was computed (add --prompt TEXT)", err=True)
    click.echo(f"wrote {out}", err=True)


@click.group()
def weights() -> None:
    """Model weights: fetch the original checkpoint files into a folder, or check what is present."""


def _specs(presets: tuple[str, ...]) -> list:

    from otas_logs.config.preset import load_preset, preset_names  # noqa: PLC0415
    from otas_logs.models.catalog import models_for  # noqa: PLC0415

    specs: dict[str, object] = {}
    for name in presets or tuple(preset_names()):
        p = load_preset(name)
        for spec in models_for(p.encoders.vision, p.encoders.language, p.refine.refiner):
            specs[spec.name] = spec
    return list(specs.values())


@weights.command("fetch")
@click.argument("directory", type=click.Path(path_type=Path))
@click.option("--preset", "presets", multiple=True, help="Only what these presets need (default: all).")
def weights_fetch(directory: Path, presets: tuple[str, ...]) -> None:
    """Download the original checkpoints a preset needs into DIRECTORY (for machines without internet).

    Example: otas-logs weights fetch weights/ --preset small
    """
    from otas_logs.models.fetch import fetch_weights  # noqa: PLC0415

    fetch_weights(_specs(presets), directory, progress=True, on_file=lambda m: click.echo(m, err=True))
    click.echo(f"use: --weights {directory}", err=True)


@weights.command("check")
@click.argument("directory", required=False, type=click.Path(path_type=Path))
@click.option("--preset", "presets", multiple=True, help="Only what these presets need (default: all).")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def weights_check(directory: Path | None, presets: tuple[str, ...], as_json: bool) -> None:
    """Say which weights are present in DIRECTORY (default: the hub caches); exit 1 if any is missing.

    Example: otas-logs weights check weights/
    """
    from otas_logs.models.fetch import check_weights  # noqa: PLC0415

    if directory is not None and not directory.is_dir():
        raise UsageError(f"{directory}: not a folder")
    statuses = check_weights(_specs(presets), directory)
    if as_json:
        rows = [{"model": s.spec.name, "present": s.present, "location": s.location} for s in statuses]
        click.echo(json.dumps(rows, indent=2))
    else:
        for status in statuses:
            click.echo(as_flags(status.describe()))
    missing = [s.spec.name for s in statuses if not s.present]
    if missing:
        where = directory if directory is not None else "the hub caches"
        raise ModelLoadError(
            f"missing in {where}: {', '.join(missing)}; run `otas-logs weights fetch DIR` where there is "
            "internet, or use --weights random for pipeline checks only"
        )


def _warm_typestore() -> None:
    """Build the ROS type store (~0.3 s of imports) while the models load; re-prompting needs it."""
    import threading  # noqa: PLC0415

    from otas_logs.ros.typestore import ros2_typestore  # noqa: PLC0415

    threading.Thread(target=ros2_typestore, name="otas-typestore", daemon=True).start()


@click.command()
@log_argument
@output_options("Output MCAP file.", "Also write a Rerun recording here.")
@click.option(
    "--foxglove-layout",
    type=click.Path(path_type=Path),
    help="Also write a Foxglove layout (.json) with panels for this run's topics here.",
)
@model_options
@prompt_options
@click.option(
    "--batch-size", type=click.IntRange(1, 256), help="Frames per model batch (default: the preset's)."
)
@click.option("--no-passthrough", is_flag=True, help="Write only the camera stream and the annotations.")
@lidar_options
@click.option(
    "--lidar-map",
    type=click.Path(path_type=Path),
    help="Label the scans from this `otas-logs map` of the log (one voxel, one label) instead of the frames.",
)
@reader_options
def annotate(
    bag: tuple[Path, ...],
    foxglove_layout: Path | None,
    batch_size: int | None,
    no_passthrough: bool,
    lidar_map: Path | None,
    outputs: OutputChoice,
    prompt: PromptChoice,
    lidar: LidarChoice,
    reader_options: ReaderOptions,
    models: ModelChoice,
) -> None:
    """Annotate a log: OTAS masks, similarity maps, overlays and tokens as new /otas/ topics in an MCAP.

    LOG...: a log, or all parts of one split recording (e.g. run_0.bag run_1.bag), read as one.

    Example: otas-logs annotate run.mcap -o run.otas.mcap --rrd run.rrd --prompt "gravel road" --negative sky

    --foxglove-layout run.layout.json: import it in Foxglove (Layouts > Import) to see run.otas.mcap.
    """
    from otas_logs.jobs.annotate import AnnotateRequest, open_annotate_input  # noqa: PLC0415
    from otas_logs.jobs.annotate import annotate as run_annotate  # noqa: PLC0415
    from otas_logs.progress import frame_progress  # noqa: PLC0415
    from otas_logs.stages.point_labels import PointLabelOptions  # noqa: PLC0415

    log = log_input_from(bag)
    out, rrd, overwrite = outputs.out, outputs.rrd, outputs.overwrite
    config = [models.preset, prompt.classes, lidar_map]
    check_outputs(log.parts, [*outputs.paths, foxglove_layout], overwrite=overwrite, config=config)
    setup = models.setup()
    prompts = prompt.prompts(setup)
    request = AnnotateRequest(
        log, out, rrd, not no_passthrough, overwrite, batch_size, foxglove_layout, lidar=lidar.topics,
        point_labels=PointLabelOptions(max_gap_ms=lidar.max_gap_ms), lidar_map=lidar_map,
    )  # fmt: skip
    # the input's errors before any model loads
    opened = open_annotate_input(request, prompts, reader_options)
    if prompts is None:
        click.echo("no prompts: writing /otas/tokens only (prompt later: `otas-logs prompt`)", err=True)
    encoders = setup.build()
    report = run_annotate(
        request, setup.preset, encoders, prompts, reader_options, progress=frame_progress, opened=opened
    )
    for warning in report.read.warnings if report.read else ():
        click.echo(f"warning: {printable(as_flags(warning))}", err=True)
    click.echo(as_flags(report.describe()))
    if setup.weights.is_random:
        click.echo("RANDOM WEIGHTS: the masks check the pipeline, they are not results", err=True)
    click.echo(f"open with: {viewer_command(rrd or out)}   (or open {out} in Foxglove)")


@click.command()
@click.argument("annotated", type=LOCATION)
@output_options(
    "Output MCAP file.",
    "Also write a Rerun recording of the new annotations here (reads the log's camera frames).",
)
@model_options
@prompt_options
@click.option("--no-passthrough", is_flag=True, help="Copy only the camera stream and the tokens.")
def prompt(
    annotated: Path,
    no_passthrough: bool,
    outputs: OutputChoice,
    prompt: PromptChoice,
    models: ModelChoice,
) -> None:
    """Answer new prompts over an annotated log from its /otas/tokens: text encoder only, no image pass.

    Example: otas-logs prompt run.otas.mcap -o run.puddles.mcap --rrd run.puddles.rrd --prompt puddle
    """
    from otas_logs.formats.provenance import read_provenance  # noqa: PLC0415
    from otas_logs.jobs.reprompt import PromptRequest, reprompt  # noqa: PLC0415
    from otas_logs.progress import frame_progress  # noqa: PLC0415

    if not exists(annotated):
        raise UsageError(f"{annotated}: log not found")
    out, rrd, overwrite = outputs.out, outputs.rrd, outputs.overwrite
    check_outputs([annotated], outputs.paths, overwrite=overwrite, config=[models.preset, prompt.classes])
    provenance = read_provenance(annotated)
    # the annotating preset and weights unless --preset / --weights
    setup = models.setup(made_with=provenance)
    prompts = prompt.prompts(setup)
    if prompts is None:
        raise UsageError("nothing to prompt for: give --prompt TEXT or --classes FILE")
    _warm_typestore()
    text = setup.text_encoder()
    refiner = setup.refiner()
    request = PromptRequest(annotated, out, overwrite, passthrough=not no_passthrough, rrd=rrd)
    report = reprompt(
        request, setup.preset, text, prompts, weights=setup.weights, refiner=refiner, progress=frame_progress
    )
    for warning in report.warnings:
        click.echo(f"warning: {printable(as_flags(warning))}", err=True)
    click.echo(as_flags(report.describe()))
    if rrd is not None:
        click.echo(f"open with: {viewer_command(rrd)}")


@click.command("prompt")
@click.argument("annotated", type=click.Path(path_type=Path, exists=True, dir_okay=False))
@model_options
@click.option("--prompt", "positive", multiple=True, default=("puddle",), show_default=True, help="Prompt.")
@click.option("--negative", multiple=True, default=("road",), show_default=True, help="Negative prompt.")
@click.option("--repeat", type=click.IntRange(1, 100), default=3, show_default=True, help="Timed runs.")
@bench_dir_option("each run's output is")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def bench_prompt(
    annotated: Path,
    positive: tuple[str, ...],
    negative: tuple[str, ...],
    repeat: int,
    work_dir: Path,
    as_json: bool,
    models: ModelChoice,
) -> None:
    """Re-prompting an annotated log without refinement: frames/s per repeat, peak RSS.

    Example: otas-logs bench prompt run.otas.mcap --weights random --device cpu
    """
    from otas_logs.bench.prompt_bench import format_prompt_bench, run_prompt_bench  # noqa: PLC0415
    from otas_logs.formats.provenance import read_provenance  # noqa: PLC0415

    provenance = read_provenance(annotated)
    setup = models.setup(made_with=provenance)
    prompts = setup.prompts(positive, negative)
    if prompts is None:  # --prompt has a default, so never; kept for the type checker
        raise UsageError("nothing to prompt for: give --prompt TEXT")
    text = setup.text_encoder()
    result = run_prompt_bench(
        annotated,
        setup.preset,
        text,
        prompts,
        weights=setup.weights,
        repeat=repeat,
        work_dir=work_dir,
    )
    click.echo(json.dumps(result.to_json_dict(), indent=2) if as_json else format_prompt_bench(result))


@click.command("precision")
@log_argument
@reader_options
@model_options
@click.option("--prompt", "positive", multiple=True, default=("road", "gravel"), show_default=True)
@click.option("--negative", multiple=True, default=("sky", "grass"), show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def bench_precision(
    bag: tuple[Path, ...],
    positive: tuple[str, ...],
    negative: tuple[str, ...],
    as_json: bool,
    reader_options: ReaderOptions,
    models: ModelChoice,
) -> None:
    """bf16 against fp32 on a log's frames: mask pixel agreement, token error, s/frame of each.

    LOG...: a log (the first 8 frames unless --max-frames or --stride say otherwise).

    Example: otas-logs bench precision out/sample.mcap --no-refine --weights random --device cpu
    """
    from otas_logs.bench.precision_bench import compare_precisions, format_precision_bench  # noqa: PLC0415
    from otas_logs.frames.reader import FrameReader  # noqa: PLC0415

    if reader_options.max_frames is None:
        reader_options = replace(reader_options, max_frames=8)
    reader = FrameReader(log_input_from(bag), reader_options)
    setup = models.setup()
    prompts = setup.prompts(positive, negative)
    if prompts is None:  # --prompt has a default, so never; kept for the type checker
        raise UsageError("nothing to prompt for: give --prompt TEXT")
    images = [frame.rgb for frame in reader]
    warned: list[str] = []

    def build(precision: Precision) -> EncoderSet:
        warned.append(precision)
        return setup.with_precision(precision).build(warn=len(warned) == 1)

    result = compare_precisions(setup.preset, build, images, prompts)
    click.echo(json.dumps(result.to_json_dict(), indent=2) if as_json else format_precision_bench(result))


@click.command("annotate")
@model_options
@click.option("--frames", type=click.IntRange(2, 100_000), default=200, show_default=True)
@click.option("--size", default="640x480", show_default=True, help="Frame size WIDTHxHEIGHT.")
@bench_dir_option("the generated log and its annotation are")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def bench_annotate(frames: int, size: str, work_dir: Path, as_json: bool, models: ModelChoice) -> None:
    """annotate end to end against the models alone on a generated JPEG log: the I/O overhead ratio.

    Example: otas-logs bench annotate --no-refine --weights random --device cpu --frames 200
    """
    from otas_logs.bench.annotate_bench import format_annotate_bench, run_annotate_bench  # noqa: PLC0415
    from otas_logs.bench.model_bench import BENCH_PROMPTS  # noqa: PLC0415

    width, height = parse_size(size)
    setup = models.setup()
    encoders = setup.build()
    result = run_annotate_bench(
        setup.preset, encoders, BENCH_PROMPTS, frames=frames, width=width, height=height, work_dir=work_dir
    )
    click.echo(json.dumps(result.to_json_dict(), indent=2) if as_json else format_annotate_bench(result))


@click.command("cameras")
@model_options
@click.option(
    "--cameras", type=click.IntRange(2, 3), default=3, show_default=True, help="Cameras in the log."
)
@click.option("--frames", type=click.IntRange(1, 100_000), default=20, show_default=True, help="Per camera.")
@click.option("--size", default="320x240", show_default=True, help="Frame size WIDTHxHEIGHT.")
@bench_dir_option("the generated log and its annotations are")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def bench_cameras(
    cameras: int, frames: int, size: str, work_dir: Path, as_json: bool, models: ModelChoice
) -> None:
    """annotate --camera all against one run per camera, on the sample with several cameras.

    Example: otas-logs bench cameras --no-refine --weights random --device cpu --cameras 3 --frames 20
    """
    from otas_logs.bench.cameras_bench import format_cameras_bench, run_cameras_bench  # noqa: PLC0415

    width, height = parse_size(size)
    models.setup()  # a bad --preset, --set or --weights is said here, not by each run
    result = run_cameras_bench(
        models.arguments(),
        cameras=cameras,
        frames=frames,
        width=width,
        height=height,
        work_dir=work_dir,
    )
    click.echo(json.dumps(result.to_json_dict(), indent=2) if as_json else format_cameras_bench(result))


@click.command("lidar")
@click.option(
    "--frames", type=click.IntRange(1, 100_000), default=20, show_default=True, help="Camera frames."
)
@click.option("--size", default="640x480", show_default=True, help="Frame size WIDTHxHEIGHT.")
@click.option(
    "--cameras", type=click.IntRange(1, 3), default=1, show_default=True, help="Cameras in the log."
)
@bench_dir_option("the generated log is")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def bench_lidar(frames: int, size: str, cameras: int, work_dir: Path, as_json: bool) -> None:
    """LiDAR point labels: ms per scan to read and deskew, and to label from the cameras (no models).

    Example: otas-logs bench lidar --frames 20 --size 640x480 --cameras 3
    """
    from otas_logs.bench.lidar_bench import format_lidar_bench, run_lidar_bench  # noqa: PLC0415

    width, height = parse_size(size)
    result = run_lidar_bench(frames=frames, width=width, height=height, cameras=cameras, work_dir=work_dir)
    click.echo(json.dumps(result.to_json_dict(), indent=2) if as_json else format_lidar_bench(result))
