"""``otas-logs label``: a dataset of images and masks from many logs (local workers or Ray)."""

from __future__ import annotations

import functools
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING

import click

from otas_logs.cli.flags import as_flags
from otas_logs.cli.options import (
    LOCATION,
    FiniteFloat,
    LidarChoice,
    ModelChoice,
    lidar_options,
    model_options,
)
from otas_logs.errors import JobFailedError, UsageError
from otas_logs.storage.urls import Location, ObjectUrl, as_location
from otas_logs.terminal import printable

if TYPE_CHECKING:
    from otas_logs.jobs.label_log import LogResult

__all__ = ["label"]


@click.command()
@click.argument("inputs", nargs=-1, required=True)
@click.option(
    "-o",
    "--out",
    "dataset",
    required=True,
    type=LOCATION,
    help="Dataset folder, or an s3:// or gs:// prefix.",
)
@click.option("--classes", "classes_path", required=True, help="TOML file of named classes.")
@model_options
@click.option(
    "--format",
    "formats",
    default="png",
    show_default=True,
    help="Comma-separated: png, coco, mcap, yolo (Ultralytics segmentation), cvat (CVAT for images 1.1), "
    "labelstudio (Label Studio pre-annotations).",
)
@click.option("--every-s", type=FiniteFloat(min=0, min_open=True), help="At most one frame per this many s.")
@click.option("--stride", type=click.IntRange(min=1), default=1, show_default=True, help="Every N-th frame.")
@click.option(
    "--camera",
    default="all",
    show_default=True,
    help="The cameras to label: all, or one by the name `otas-logs info` prints (in every log).",
)
@click.option("--workers", type=click.IntRange(1, 256), default=1, show_default=True, help="Local processes.")
@click.option(
    "--ray", "use_ray", is_flag=True, help="Run each log as a Ray task (a local instance by default)."
)
@click.option(
    "--backend",
    "backend_name",
    type=click.Choice(["local", "ray"]),
    default="local",
    show_default=True,
    help="ray: as --ray (on RAY_ADDRESS's cluster when it is set).",
)
@click.option("--ray-address", help="The Ray cluster to run on (implies --ray), e.g. ray://head:10001.")
@click.option("--overwrite", is_flag=True, help="Relabel a dataset made with another configuration.")
@lidar_options
def label(
    inputs: tuple[str, ...],
    dataset: Location,
    classes_path: str,
    formats: str,
    every_s: float | None,
    stride: int,
    camera: str,
    workers: int,
    use_ray: bool,
    backend_name: str,
    ray_address: str | None,
    overwrite: bool,
    lidar: LidarChoice,
    models: ModelChoice,
) -> None:
    """Label logs into a training dataset: images, index masks, COCO RLE, manifest; resumable.

    INPUT: log files, folders (searched for logs) or globs.

    Example: otas-logs label runs/ -o dataset --classes classes.toml --format png,coco --every-s 1
    """
    from otas_logs.jobs.label import FORMATS, LabelJob, run_label_job  # noqa: PLC0415
    from otas_logs.jobs.label_backends import in_process, ray_tasks, worker_processes  # noqa: PLC0415
    from otas_logs.progress import frame_progress  # noqa: PLC0415

    chosen = frozenset(f.strip() for f in formats.split(",") if f.strip())
    unknown = sorted(chosen - set(FORMATS))
    if unknown or not chosen:
        raise UsageError(f"--format {formats!r}: choose from {', '.join(FORMATS)}")
    if every_s is not None and stride != 1:
        raise UsageError("--every-s and --stride exclude each other")
    _check_dataset_path(dataset, inputs, [models.preset, classes_path])
    setup = models.setup()
    prompts = setup.prompts(classes=classes_path)
    if prompts is None:  # a classes file always has classes; kept for the type checker
        raise UsageError(f"{classes_path}: no classes")
    device = str(setup.runtime.device)
    job = LabelJob(
        inputs,
        dataset,
        setup.preset,
        prompts,
        setup.weights,
        device,
        chosen,
        every_s,
        stride,
        overwrite,
        camera=camera,
        lidar=lidar.topics,
        lidar_max_gap_ms=lidar.max_gap_ms,
    )
    if use_ray or ray_address or backend_name == "ray":
        # a local instance takes --workers CPUs when given, else all of them
        backend = ray_tasks(
            ray_address,
            num_cpus=workers if workers > 1 else None,
            gpus_per_task=setup.preset.runtime.gpus_per_task,
        )
    elif workers > 1:
        backend = worker_processes(workers, _cuda_count() if device.startswith("cuda") else 0)
    else:
        backend = functools.partial(in_process, progress=frame_progress)
    if setup.weights.is_random:
        from otas_logs.models.weights import RANDOM_WEIGHTS_WARNING  # noqa: PLC0415

        click.echo(as_flags(RANDOM_WEIGHTS_WARNING), err=True)

    started = time.perf_counter()

    def progress(r: LogResult, done: int, total: int) -> None:
        rate = f" ({r.frames / r.seconds:.2f} frames/s)" if r.seconds and r.frames else ""
        elapsed = time.perf_counter() - started
        eta = elapsed / done * (total - done)
        head = f"[{done}/{total} logs, {elapsed:.0f} s, ETA {eta:.0f} s]"
        status = printable(as_flags(f"{r.stem}: {r.status}"))
        click.echo(f"{head} {status}, {r.frames} frames{rate}", err=True)

    report = run_label_job(job, backend=backend, on_result=progress)
    click.echo(report.table())
    if report.failed:
        names = ", ".join(r.stem for r in report.failed)
        raise JobFailedError(
            f"{len(report.failed)} of {len(report.results)} logs failed: {names} (see {dataset}/job.json)"
        )


def _check_dataset_path(dataset: Location, inputs: tuple[str, ...], config: list[object]) -> None:
    """-o names a folder of its own: not an input nor a --classes / --preset file, and no log
    input inside it (--overwrite empties its subfolders, and the logs under it are not searched)."""
    if isinstance(dataset, ObjectUrl):
        for item in inputs:
            location = as_location(item)
            if isinstance(location, ObjectUrl) and location.within(dataset):
                raise UsageError(f"{item}: an input inside the dataset prefix {dataset} (-o names another)")
        return
    root = Path(os.path.realpath(dataset))
    for item, is_log in [*((i, True) for i in inputs), *((str(c), False) for c in config if c)]:
        if not Path(item).exists():  # globs and preset names: the job expands them, and skips the dataset
            continue
        real = Path(os.path.realpath(item))
        if real == root:
            raise UsageError(f"-o {dataset}: is the input {item}; the dataset needs a folder of its own")
        if is_log and real.is_relative_to(root):
            raise UsageError(f"{item}: an input inside the dataset folder {dataset} (-o must name another)")


def _cuda_count() -> int:
    import torch  # noqa: PLC0415

    return torch.cuda.device_count()
