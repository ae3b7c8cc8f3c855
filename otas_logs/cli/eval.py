"""``otas-logs eval``: score OTAS on ORFD, RELLIS-3D or a log with ground truth."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import click

from otas_logs.cli.flags import as_flags
from otas_logs.cli.options import (
    LOCATION,
    ModelChoice,
    check_outputs,
    model_options,
    window_option,
    window_override,
)
from otas_logs.errors import UsageError
from otas_logs.storage.objects import exists
from otas_logs.storage.urls import Location, ObjectUrl, local_path

if TYPE_CHECKING:
    from otas_logs.eval.report import EvalRun
    from otas_logs.jobs.setup import ModelSetup

__all__ = ["eval_command"]

# The paper's protocol presets: ORFD with its prompts and k = C_r = 4, the RELLIS-3D ablation.
_DEFAULT_PRESETS = {"orfd": "orfd", "rellis": "rellis", "log": "small"}


@click.command("eval")
@click.argument("dataset", type=LOCATION)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["orfd", "rellis", "log", "semantickitti"]),
    required=True,
    help="Layout (semantickitti: a `label` LiDAR folder against --truth label files).",
)
@model_options
@click.option("--classes", "classes_path", help="TOML classes file (--format log: the classes to score).")
@click.option("--split", default="testing", show_default=True, help="ORFD split folder or RELLIS .lst name.")
@click.option(
    "--gt-topic",
    "gt_topics",
    multiple=True,
    default=["/ground_truth/semantic"],
    show_default=True,
    help="--format log: GT topic; with --camera all one per camera, under its namespace.",
)
@click.option(
    "--camera",
    help="--format log: the camera to score (as `info` names it), or 'all' (per camera and overall).",
)
@click.option("--compare", help="Comma-separated presets to run side by side (instead of --preset).")
@click.option("--max-frames", type=click.IntRange(min=1), help="Score at most this many frames.")
@click.option(
    "--3d", "three_d", is_flag=True, help="--format log: map the log and score its voxels (OTAS Spatial)."
)
@click.option(
    "--points",
    is_flag=True,
    help="--format log: label the LiDAR scans from the cameras and score their points.",
)
@click.option("--lidar", "lidar_topic", help="--points: the scan topic (default: the sample's).")
@click.option(
    "--lidar-truth", "lidar_truth", help="--points: per-point ground truth, a cloud with a 'label' field."
)
@click.option(
    "--lidar-map", type=click.Path(path_type=Path), help="--points: label from this map of the log instead."
)
@click.option(
    "--truth", type=click.Path(path_type=Path), help="semantickitti: the ground-truth sequence folder."
)
@click.option(
    "--ontology",
    default="semantickitti",
    show_default=True,
    help="semantickitti: the ground truth's ids: semantickitti, rellis, or a semantic-kitti-api YAML.",
)
@click.option(
    "--class-map",
    "class_maps",
    multiple=True,
    help="semantickitti: NAME=ID[+ID...], a class's ground-truth ids (default: the id of its name).",
)
@window_option
@click.option(
    "--report",
    type=click.Path(path_type=Path),
    help="Write the markdown table here, and the threshold sweep beside it (NAME.sweep.csv, .png).",
)
@click.option("--json", "json_path", type=click.Path(path_type=Path), help="Write the results as JSON here.")
@click.option("--overwrite", is_flag=True, help="Replace the --report, --json and sweep files if they exist.")
def eval_command(
    dataset: Path,
    fmt: str,
    classes_path: str | None,
    split: str,
    gt_topics: tuple[str, ...],
    camera: str | None,
    compare: str | None,
    max_frames: int | None,
    three_d: bool,
    points: bool,
    lidar_topic: str | None,
    lidar_truth: str | None,
    lidar_map: Path | None,
    truth: Path | None,
    ontology: str,
    class_maps: tuple[str, ...],
    window: int | None,
    report: Path | None,
    json_path: Path | None,
    overwrite: bool,
    models: ModelChoice,
) -> None:
    """Evaluate OTAS against ground truth: IoU, F-score, precision, recall per class, pooled over all
    frames and averaged over frames, with TP/FP/FN counts and frames/s.

    Example: otas-logs eval ORFD --format orfd --preset small --report orfd.md
    """
    from otas_logs.eval import datasets  # noqa: PLC0415
    from otas_logs.eval.report import markdown_report  # noqa: PLC0415
    from otas_logs.eval.sweep import sweep_paths, write_sweep  # noqa: PLC0415
    from otas_logs.jobs.evaluate import evaluate, evaluate_map  # noqa: PLC0415

    if _label_files(fmt, dataset, truth, ontology, class_maps, (report, json_path), overwrite=overwrite):
        return
    _check_arguments(dataset, fmt, compare=compare, preset=models.preset, three_d=three_d, camera=camera)
    lidar = _lidar_topics(dataset, fmt, points, three_d, (lidar_topic, lidar_truth, lidar_map))
    if three_d and (len(gt_topics) > 1 or "=" in gt_topics[0]):
        raise UsageError("--3d scores one map against one --gt-topic TOPIC (CAMERA=TOPIC pairs cameras)")
    default = "spatial" if three_d else _DEFAULT_PRESETS[fmt]
    names = [n.strip() for n in compare.split(",") if n.strip()] if compare else [models.preset or default]
    # the sweep's files go beside the report, or beside the JSON without one; 3D and points have none
    base = report or json_path
    sweep_files = None if base is None or three_d or lidar is not None else sweep_paths(base)
    outputs = [report, json_path, *(sweep_files or ())]
    check_outputs([dataset], outputs, overwrite=overwrite, config=[*names, classes_path], what="dataset")
    runs = []
    for name in names:
        setup = replace(models, preset=name).setup(window_override(window) if three_d else ())
        if three_d:
            prompts = setup.prompts(classes=classes_path) or datasets.log_classes(
                dataset, setup.preset.prompts
            )
            encoders = setup.build(refiner=False)
            runs.append(
                evaluate_map(
                    dataset,
                    setup.preset,
                    encoders,
                    prompts,
                    gt_topic=gt_topics[0],
                    max_frames=max_frames,
                )
            )
            continue
        if lidar is not None:
            runs.append(_points_run(dataset, setup, classes_path, lidar, camera, max_frames, lidar_map))
            continue
        if fmt == "orfd":
            protocol = datasets.orfd_protocol(dataset, split, setup.preset.prompts)
        elif fmt == "rellis":
            protocol = datasets.rellis_protocol(dataset, split, setup.preset.prompts)
        else:
            given = setup.prompts(classes=classes_path)  # None: every class the log names
            protocol = datasets.log_protocol(dataset, given, gt_topics, setup.preset.prompts, camera)
        for note in protocol.notes:
            click.echo(f"warning: {as_flags(note)}", err=True)
        said = len(protocol.notes)
        encoders = setup.build()
        run = evaluate(
            protocol,
            setup.preset,
            encoders,
            config=setup.preset.name,
            dataset=dataset.name,
            max_frames=max_frames,
            sweep=sweep_files is not None,
        )
        for note in protocol.notes[said:]:  # what the frames told on the way
            click.echo(f"warning: {as_flags(note)}", err=True)
        if run.frames == 0:
            raise UsageError(f"{dataset}: no frame with ground truth was read")
        runs.append(run)
    names_of_files = [p.name for p in sweep_files] if sweep_files else []
    text = markdown_report(runs, sweep_files=names_of_files)
    click.echo(text)
    _write_text(report, text, overwrite=overwrite)
    _write_text(json_path, json.dumps([r.to_json_dict() for r in runs], indent=2), overwrite=overwrite)
    if sweep_files is not None:
        swept = [(r.config, r.sweep) for r in runs if r.sweep is not None]
        write_sweep(swept, *sweep_files, overwrite=overwrite)
        click.echo(f"wrote {sweep_files[0]} and {sweep_files[1]}", err=True)


def _label_files(
    fmt: str,
    predicted: Location,
    truth: Path | None,
    ontology: str,
    class_maps: tuple[str, ...],
    outputs: tuple[Path | None, Path | None],
    *,
    overwrite: bool,
) -> bool:
    """--format semantickitti: files against files, no models; False for the other formats."""
    if isinstance(predicted, ObjectUrl) and fmt != "log":
        raise UsageError(f"{predicted}: --format {fmt} reads a dataset folder on disk (a URL: --format log)")
    from otas_logs.eval.report import markdown_report  # noqa: PLC0415
    from otas_logs.jobs.evaluate_points import evaluate_label_files  # noqa: PLC0415

    if fmt != "semantickitti":
        if truth is not None or class_maps:
            raise UsageError("--truth and --class-map are for --format semantickitti")
        return False
    report, json_path = outputs
    if truth is None:
        raise UsageError("--format semantickitti needs --truth GROUND_TRUTH_FOLDER")
    check_outputs([predicted, truth], [report, json_path], overwrite=overwrite, what="label folder")
    mapping: dict[str, list[int]] = {}
    for item in class_maps:
        name, _, ids = item.partition("=")
        try:
            mapping[name.strip()] = [int(i) for i in ids.split("+")]
        except ValueError as err:
            raise UsageError(f"--class-map {item!r}: NAME=ID or NAME=ID+ID+...") from err
    run = evaluate_label_files(local_path(predicted), truth, ontology_name=ontology, class_map=mapping)
    text = markdown_report([run])
    click.echo(text)
    _write_text(report, text, overwrite=overwrite)
    _write_text(json_path, json.dumps([run.to_json_dict()], indent=2), overwrite=overwrite)
    return True


def _lidar_topics(
    dataset: Path, fmt: str, points: bool, three_d: bool, given: tuple[str | None, str | None, Path | None]
) -> tuple[str, str] | None:
    """--points: the scan topic and its ground truth, given or the sample's."""
    from otas_logs.jobs.evaluate_points import lidar_truth_topics  # noqa: PLC0415

    lidar, truth, lidar_map = given
    if not points:
        if lidar or truth or lidar_map:
            raise UsageError("--lidar, --lidar-truth and --lidar-map are for --points")
        return None
    if fmt != "log" or three_d:
        raise UsageError("--points needs --format log (a log with scans, cameras and poses), without --3d")
    known = lidar_truth_topics(dataset)
    lidar, truth = lidar or (known[0] if known else None), truth or (known[1] if known else None)
    if lidar is None or truth is None:
        raise UsageError(f"{dataset}: name the scan topic (--lidar) and its ground truth (--lidar-truth)")
    return lidar, truth


def _points_run(
    dataset: Path,
    setup: ModelSetup,
    classes_path: str | None,
    lidar: tuple[str, str],
    camera: str | None,
    max_frames: int | None,
    lidar_map: Path | None,
) -> EvalRun:
    from otas_logs.eval import datasets  # noqa: PLC0415
    from otas_logs.jobs.evaluate_points import evaluate_points  # noqa: PLC0415

    prompts = setup.prompts(classes=classes_path) or datasets.log_classes(dataset, setup.preset.prompts)
    encoders = setup.build()
    return evaluate_points(
        dataset,
        setup.preset,
        encoders,
        prompts,
        lidar_topic=lidar[0],
        truth_topic=lidar[1],
        camera=camera,
        max_frames=max_frames,
        lidar_map=lidar_map,
    )


def _check_arguments(
    dataset: Path, fmt: str, *, compare: str | None, preset: object, three_d: bool, camera: str | None
) -> None:
    if not exists(dataset):
        raise UsageError(f"{dataset}: dataset not found")
    if compare and preset:
        raise UsageError("--compare and --preset exclude each other")
    if three_d and fmt != "log":
        raise UsageError("--3d needs --format log (a log with depth, poses and a ground-truth topic)")
    if fmt != "log" and camera is not None:
        raise UsageError(f"--camera is for --format log (a log's cameras), not --format {fmt}")
    if three_d and camera is not None:
        raise UsageError("--3d scores one map of the log's camera: without --camera")


def _write_text(path: Path | None, content: str, *, overwrite: bool) -> None:

    from otas_logs.writers.atomic import atomic_output  # noqa: PLC0415

    if path is not None:
        with atomic_output(path, overwrite=overwrite) as temporary:
            temporary.write_text(content, encoding="utf-8")
