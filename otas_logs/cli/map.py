"""The 3D commands: ``map`` (a log to a voxel map), ``query`` (new prompts on a map), ``bench map``."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import click

from otas_logs.cli.flags import as_flags
from otas_logs.cli.options import (
    LOCATION,
    FiniteFloat,
    ModelChoice,
    OutputChoice,
    PromptChoice,
    check_outputs,
    log_argument,
    log_input_from,
    model_options,
    output_options,
    parse_size,
    prompt_options,
    reader_options,
    viewer_command,
    window_option,
    window_override,
)
from otas_logs.errors import UsageError
from otas_logs.frames.options import ReaderOptions
from otas_logs.storage.objects import exists
from otas_logs.terminal import printable

__all__ = ["bench_map", "map_command", "query"]


@click.command("map")
@log_argument
@output_options("Output map MCAP file.", "Also write a Rerun recording here.")
@model_options
@prompt_options
@click.option("--voxel-m", type=FiniteFloat(min=0.01), help="Voxel size in metres (default: the preset's).")
@window_option
@reader_options
def map_command(
    bag: tuple[Path, ...],
    voxel_m: float | None,
    window: int | None,
    outputs: OutputChoice,
    prompt: PromptChoice,
    reader_options: ReaderOptions,
    models: ModelChoice,
) -> None:
    """Build a language-queryable 3D voxel map from a log with depth and poses (OTAS Spatial).

    LOG...: a log, or all parts of one split recording, read as one. Keyframe gating
    (--min-translation-m, --min-rotation-deg, --stride) picks the views.

    Example: otas-logs map run.mcap -o run.map.mcap --rrd run.map.rrd --prompt tree --negative sky
    """
    from otas_logs.jobs.map import MapRequest, build_map  # noqa: PLC0415
    from otas_logs.progress import frame_progress, step_progress  # noqa: PLC0415

    log = log_input_from(bag)
    out, rrd, overwrite = outputs.out, outputs.rrd, outputs.overwrite
    check_outputs(log.parts, outputs.paths, overwrite=overwrite, config=[models.preset, prompt.classes])
    models = models.or_preset("spatial")
    extra = (f"spatial.voxel_size_m={voxel_m}",) if voxel_m is not None else ()
    setup = models.setup(extra + window_override(window))
    if setup.preset.refine.refiner != "none":
        click.echo(f"note: {setup.preset.name}: the map does not use the SAM 2.1 refiner", err=True)
    prompts = prompt.prompts(setup)
    encoders = setup.build(refiner=False)
    request = MapRequest(log, out, rrd, overwrite=overwrite)
    report = build_map(
        request,
        setup.preset,
        encoders,
        prompts,
        reader_options,
        progress=frame_progress,
        pass_progress=step_progress,
        notify=lambda line: click.echo(as_flags(line), err=True),
    )
    for warning in report.read.warnings if report.read else ():
        click.echo(f"warning: {printable(as_flags(warning))}", err=True)
    click.echo(as_flags(report.describe()))
    if setup.weights.is_random:
        click.echo("RANDOM WEIGHTS: the map checks the pipeline, its labels are not results", err=True)
    click.echo(f"open with: {viewer_command(rrd or out)}")


@click.command()
@click.argument("map_path", metavar="MAP", type=LOCATION)
@click.option("-o", "--out", type=LOCATION, help="Write the scored map as MCAP here.")
@click.option("--rrd", type=LOCATION, help="Write a Rerun recording of the scored map.")
@click.option("--ply", type=LOCATION, help="Write the scored voxels as a PLY point cloud.")
@model_options
@prompt_options
@click.option(
    "--threshold", type=FiniteFloat(), help="Threshold for every class (default: the preset's or the file's)."
)
@click.option("--overwrite", is_flag=True, help="Replace existing outputs.")
def query(
    map_path: Path,
    out: Path | None,
    rrd: Path | None,
    ply: Path | None,
    threshold: float | None,
    overwrite: bool,
    prompt: PromptChoice,
    models: ModelChoice,
) -> None:
    """Answer new prompts on a saved voxel map with the text encoder alone.

    Example: otas-logs query run.map.mcap --prompt puddle --negative road --ply puddles.ply
    """
    from otas_logs.formats.stored_map import map_provenance  # noqa: PLC0415
    from otas_logs.jobs.query import QueryRequest, query_map  # noqa: PLC0415

    if not exists(map_path):
        raise UsageError(f"{map_path}: map not found")
    config = [models.preset, prompt.classes]
    check_outputs([map_path], [out, rrd, ply], overwrite=overwrite, config=config, what="map")
    provenance = map_provenance(map_path)
    setup = models.setup(made_with=provenance)
    prompts = prompt.prompts(setup)
    if prompts is None:
        raise UsageError("nothing to query: give --prompt TEXT or --classes FILE")
    if threshold is not None:
        classes = tuple(dataclasses.replace(c, threshold=threshold) for c in prompts.classes)
        prompts = dataclasses.replace(prompts, classes=classes)
    text = setup.text_encoder()
    request = QueryRequest(map_path, out, rrd, ply, overwrite)
    report = query_map(request, setup.preset, text, prompts, weights=setup.weights)
    click.echo(as_flags(report.describe()))


@click.command("map")
@model_options
@click.option("--views", default="10,50,250", show_default=True, help="Comma-separated view counts.")
@click.option("--size", default="640x480", show_default=True, help="Frame size WIDTHxHEIGHT.")
@window_option
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def bench_map(views: str, size: str, window: int | None, as_json: bool, models: ModelChoice) -> None:
    """OTAS Spatial on generated views: time split per stage, peak memory, keyframes spilled.

    Keyframes past runtime.keyframe_memory_mb (--set) spill to the system's temporary folder.

    Example: otas-logs bench map --weights random --device cpu --views 10,50
    """
    from otas_logs.bench.map_bench import format_map_bench, run_map_bench  # noqa: PLC0415
    from otas_logs.progress import step_progress  # noqa: PLC0415

    try:
        counts = [int(v) for v in views.split(",") if v.strip()]
    except ValueError:
        raise UsageError(f"--views {views!r}: give comma-separated integers, e.g. 10,50,250") from None
    if not counts or min(counts) < 1:
        raise UsageError(f"--views {views!r}: give positive view counts")
    width, height = parse_size(size)
    setup = models.or_preset("spatial").setup(window_override(window))
    encoders = setup.build(refiner=False)
    results = run_map_bench(
        setup.preset,
        encoders,
        counts,
        width=width,
        height=height,
        progress=step_progress,
        notify=lambda line: click.echo(as_flags(line), err=True),
    )
    if as_json:
        click.echo(json.dumps([r.to_json_dict() for r in results], indent=2))
    else:
        click.echo(format_map_bench(results))
