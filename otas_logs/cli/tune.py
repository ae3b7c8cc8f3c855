"""``otas-logs tune``: the local prompt-tuning page over an annotated log (otas_logs.tune)."""

from __future__ import annotations

import contextlib
import functools
import logging
from pathlib import Path
from typing import TYPE_CHECKING

import click

from otas_logs.cli.options import LOCATION, ModelChoice, check_outputs, model_options
from otas_logs.errors import InputLogError, PipelineConfigError, UsageError
from otas_logs.storage.objects import exists

if TYPE_CHECKING:
    from otas_logs.jobs.setup import ModelSetup
    from otas_logs.models.protocols import MaskRefiner

__all__ = ["tune"]


@click.command()
@click.argument("annotated", type=LOCATION)
@click.option(
    "-o",
    "--out",
    type=click.Path(path_type=Path),
    help="The --classes TOML file the page saves (default: ANNOTATED's name with .classes.toml).",
)
@click.option(
    "--frames", type=click.IntRange(1, 1000), default=32, show_default=True, help="Frames in the sample."
)
@click.option(
    "--port", type=click.IntRange(0, 65535), default=0, help="Port on 127.0.0.1 (default: a free one)."
)
@click.option(
    "--camera",
    help="Sample this camera's frames only (its name, as `info` prints it); default every camera's.",
)
@model_options
@click.option("--overwrite", is_flag=True, help="Let the page replace OUT if it exists.")
def tune(
    annotated: Path,
    out: Path | None,
    frames: int,
    port: int,
    camera: str | None,
    overwrite: bool,
    models: ModelChoice,
) -> None:
    """Choose prompts on a local web page: masks over a sample of an annotated log update as you type.

    Serves on 127.0.0.1 until Ctrl-C; the page saves a --classes file for annotate, prompt and label.

    Example: otas-logs tune run.otas.mcap --frames 32 -o run.classes.toml
    """
    from otas_logs.formats.annotated_cameras import choose_camera  # noqa: PLC0415
    from otas_logs.formats.annotated_log import AnnotatedLog, require_tokens  # noqa: PLC0415
    from otas_logs.tune.server import TuneServer, create_app  # noqa: PLC0415
    from otas_logs.tune.session import TuneSession, load_sample  # noqa: PLC0415
    from otas_logs.tune.state import state_from_provenance  # noqa: PLC0415

    if not exists(annotated):
        raise UsageError(f"{annotated}: log not found")
    out = out or annotated.with_name(annotated.name.removesuffix(".mcap") + ".classes.toml")
    check_outputs([annotated], [out], overwrite=overwrite, config=[models.preset])
    require_tokens(annotated)
    log = AnnotatedLog.open(annotated)  # its provenance, cameras and tokens checked once
    choose_camera(log.cameras, camera, annotated)  # before any model loads
    provenance = log.provenance
    setup = models.setup(made_with=provenance)  # the annotating preset and weights
    text = setup.text_encoder()
    sample = load_sample(log, text, frames, camera)
    # built on the page's first refinement request: start-up stays fast
    refiner = functools.partial(_refiner, setup) if setup.preset.refine.refiner != "none" else None
    why = "--no-refine was given" if not models.refine else _no_refiner_reason()
    session = TuneSession(
        sample, setup.preset, text, refiner=refiner, refine_unavailable=why, source=annotated
    )
    warning = (
        "RANDOM WEIGHTS: these masks check the page and its speed; they are not segmentation results"
        if setup.weights.is_random
        else ""
    )
    try:  # the page starts from the classes the log was annotated with
        initial = state_from_provenance(provenance.get("prompts"))
    except PipelineConfigError as err:
        raise InputLogError(f"{annotated}: provenance prompts: {err}") from err
    app = create_app(session, out=out, overwrite=overwrite, warning=warning, initial=initial)
    server = TuneServer(app, port)
    click.echo(f"{len(sample)} frames of {annotated.name} loaded; saving to {out}")
    logging.getLogger("werkzeug").setLevel(logging.WARNING)  # no line per request
    click.echo(f"open {server.url}   (Ctrl-C to stop)")
    # Ctrl-C is the way to stop a server, not an error (werkzeug ends serve_forever on it quietly);
    # SIGTERM raises Terminated through it: exit 143, the socket closed on the way
    with contextlib.suppress(KeyboardInterrupt):
        server.serve_forever()
    click.echo("stopped", err=True)


def _refiner(setup: ModelSetup) -> MaskRefiner:

    built = setup.refiner()
    if built is None:  # the preset named one when the page was made
        raise UsageError("the preset names no refiner")
    return built


def _no_refiner_reason() -> str:
    return (
        "the log was annotated without a SAM 2.1 refiner; to refine here, name one: "
        "--set refine.refiner=sam2.1_hiera_t"
    )
