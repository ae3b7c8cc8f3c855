"""CLI options and commands that run models: ``features`` and ``weights``; ``bench`` uses the options.

Like ``cli.py`` this imports only click at start-up; the model libraries load when a command runs.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import click

from otas_logs.errors import UsageError

if TYPE_CHECKING:
    from otas_logs.config.preset import Preset
    from otas_logs.models.runtime import Runtime
    from otas_logs.models.weights import WeightsSource

__all__ = ["ModelSetup", "features", "model_options", "model_setup", "weights"]


def model_options(command: Callable[..., None]) -> Callable[..., None]:
    """--preset, --set, --no-refine, --weights, --device: shared by every command that runs models."""
    options = [
        click.option("--preset", default="small", show_default=True, help="Preset name or .toml file."),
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
            default="hub",
            show_default=True,
            help="hub (library caches), random (seeded, checks only) or a folder of checkpoint files.",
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


def model_setup(params: dict[str, object], extra_overrides: tuple[str, ...] = ()) -> ModelSetup:
    from otas_logs.config.preset import load_preset  # noqa: PLC0415
    from otas_logs.models.runtime import Runtime, resolve_device  # noqa: PLC0415
    from otas_logs.models.weights import parse_weights  # noqa: PLC0415

    overrides = (*params["overrides"], *extra_overrides)  # type: ignore[misc]
    preset = load_preset(str(params["preset"]), overrides, refine=not params["no_refine"])
    weights_source = parse_weights(str(params["weights_text"]))
    device_text = str(params["device"])
    if device_text == "auto":
        import torch  # noqa: PLC0415

        device_text = "cuda" if torch.cuda.is_available() else "cpu"
    return ModelSetup(preset, weights_source, Runtime(resolve_device(device_text), preset.runtime.precision))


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
    help="CLIP input statistics (default: the preset's, clip; imagenet reproduces the reference code).",
)
@click.option("--overwrite", is_flag=True, help="Replace OUT if it exists.")
def features(
    image: str,
    out: str,
    positive: tuple[str, ...],
    negative: tuple[str, ...],
    clip_normalization: str | None,
    overwrite: bool,
    **params: object,
) -> None:
    """Run the OTAS stages on one image and save the intermediate arrays as .npz.

    Example: otas-logs features frame.png --prompt road --negative sky -o frame.npz
    """
    from otas_logs.jobs.features import compute_features, describe, read_rgb_image, write_features  # noqa: PLC0415
    from otas_logs.models.build import build_encoders  # noqa: PLC0415
    from otas_logs.sinks.atomic import check_output_path  # noqa: PLC0415
    from otas_logs.stages.prompting import PromptSet  # noqa: PLC0415

    extra = (f"encoders.clip_normalization={clip_normalization}",) if clip_normalization else ()
    setup = model_setup(params, extra)
    check_output_path(Path(out), overwrite=overwrite)
    rgb = read_rgb_image(image)
    prompts = PromptSet.from_config(setup.preset.prompts, positive=positive, negative=negative)
    if prompts is None and negative:
        raise UsageError("--negative needs positive prompts: add --prompt TEXT (or a preset with prompts)")
    encoders = build_encoders(setup.preset, setup.weights, setup.runtime)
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

    fetch_weights(_specs(presets), directory, on_file=lambda m: click.echo(m, err=True))
    click.echo(f"use: --weights {directory}", err=True)


@weights.command("check")
@click.argument("directory", required=False, type=click.Path(path_type=Path))
@click.option("--preset", "presets", multiple=True, help="Only what these presets need (default: all).")
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
def weights_check(directory: Path | None, presets: tuple[str, ...], as_json: bool) -> None:
    """Say which weights are present in DIRECTORY (default: the hub caches); exit 1 if any is missing.

    Example: otas-logs weights check weights/
    """
    from otas_logs.errors import ModelLoadError  # noqa: PLC0415
    from otas_logs.models.fetch import check_weights  # noqa: PLC0415

    if directory is not None and not directory.is_dir():
        raise UsageError(f"{directory}: not a folder")
    statuses = check_weights(_specs(presets), directory)
    if as_json:
        rows = [{"model": s.spec.name, "present": s.present, "location": s.location} for s in statuses]
        click.echo(json.dumps(rows, indent=2))
    else:
        for status in statuses:
            click.echo(status.describe())
    missing = [s.spec.name for s in statuses if not s.present]
    if missing:
        where = directory if directory is not None else "the hub caches"
        raise ModelLoadError(
            f"missing in {where}: {', '.join(missing)}; run `otas-logs weights fetch DIR` where there is "
            "internet, or use --weights random for pipeline checks only"
        )
