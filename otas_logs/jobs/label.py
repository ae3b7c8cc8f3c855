"""``otas-logs label``: many logs in, a training-ready dataset out; resumable, local or on Ray.

The dataset folder holds ``images/``, ``masks/``, ``coco/``, ``annotated/`` (per log),
``classes.json``, ``labelmap.txt`` (CVAT), ``manifest.jsonl`` and ``job.json`` (parameters, their
hash, per-log status and published outputs). Each log is labelled by :func:`label_log` into
``.staging/<stem>`` and moved into place when done, then ``job.json`` is rewritten: an interrupted
job resumes by redoing only the logs not marked done, and a changed configuration is refused unless
``overwrite``. A run holds the dataset's lock; what it may delete is in :mod:`label_dataset`.
"""

from __future__ import annotations

import dataclasses
import glob
import hashlib
import json
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from otas_logs.config.label_ids import BACKGROUND_ID, IGNORE_ID
from otas_logs.config.preset import Preset
from otas_logs.errors import InputNotFoundError, OutputExistsError, UsageError
from otas_logs.jobs.label_dataset import LocalDataset, owned, safe_stem
from otas_logs.jobs.label_log import LogResult, LogTask, label_log
from otas_logs.jobs.label_objects import ObjectDataset
from otas_logs.models.build import software_version
from otas_logs.models.weights import WeightsSource
from otas_logs.sinks.label_studio import labeling_config
from otas_logs.sinks.yolo_seg import data_yaml
from otas_logs.sources.log_input import LOG_SUFFIXES
from otas_logs.stages.prompting import PromptSet
from otas_logs.storage.objects import is_folder, list_prefix
from otas_logs.storage.urls import Location, ObjectUrl, as_location

# what a label run reads and writes its dataset through: a folder, or a prefix in object storage
DatasetStore = LocalDataset | ObjectDataset

__all__ = ["FORMATS", "LabelJob", "LabelReport", "find_logs", "run_label_job"]

FORMATS = ("png", "coco", "mcap", "yolo", "cvat", "labelstudio")


@dataclass(frozen=True)
class LabelJob:
    """An ``otas-logs label`` job: the logs, the dataset folder and what goes into it.

    Attributes:
        inputs: Log files, folders (searched for logs) or globs.
        dataset: The dataset folder.
        preset: The preset the models follow.
        prompts: The classes (mask value i + 1 is class i).
        weights: Where the models' weights come from.
        device: The torch device the logs are labelled on.
        formats: What is written, of :data:`FORMATS`.
        every_s: At most one frame per this many seconds of header stamps, per camera; None: every
            frame ``stride`` keeps.
        stride: Every N-th frame.
        overwrite: Whether a dataset made with another configuration may be relabelled.
        camera: ``all`` cameras of each log, or the one of this name.
        lidar: The point-cloud topics to label: None every point cloud, ``()`` none.
        lidar_max_gap_ms: A scan is labelled from camera frames at most this far from its stamp.
    """

    inputs: tuple[str, ...]
    dataset: Location
    preset: Preset
    prompts: PromptSet
    weights: WeightsSource
    device: str = "cpu"
    formats: frozenset[str] = frozenset({"png"})
    every_s: float | None = None
    stride: int = 1
    overwrite: bool = False
    camera: str = "all"  # every camera of each log, or the one of this name
    lidar: tuple[str, ...] | None = None  # scans to label (frames.scans): None every point cloud, () none
    lidar_max_gap_ms: float = 75.0

    def config(self) -> dict:
        """What the dataset's content depends on (not where or how fast it runs)."""
        preset = {k: v for k, v in self.preset.to_dict().items() if k not in ("runtime", "description")}
        return {
            "preset": preset,
            "prompts": self.prompts.to_dict(),
            "weights": self.weights.describe(),
            "formats": sorted(self.formats),
            "every_s": self.every_s,
            "stride": self.stride,
            "camera": self.camera,  # which cameras, and so the folder layout (one or per camera)
            # only when asked for: datasets made before scans were labelled keep their hash
            **({"lidar": list(self.lidar)} if self.lidar is not None else {}),
            **({"lidar_max_gap_ms": self.lidar_max_gap_ms} if self.lidar_max_gap_ms != 75.0 else {}),
        }

    def config_hash(self) -> str:
        return hashlib.sha256(json.dumps(self.config(), sort_keys=True).encode()).hexdigest()[:16]


@dataclass
class LabelReport:
    results: dict[str, LogResult] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)

    @property
    def failed(self) -> list[LogResult]:
        return [r for r in self.results.values() if r.status != "done"]

    def table(self) -> str:
        lines = [f"{'log':<32} {'status':<8} {'frames':>7} {'s':>8}  error"]
        for stem in self.skipped:
            lines.append(f"{stem:<32} {'done':<8} {'':>7} {'':>8}  (already labelled, skipped)")
        for r in self.results.values():
            lines.append(f"{r.stem:<32} {r.status:<8} {r.frames:7d} {r.seconds:8.1f}  {r.error or ''}")
        return "\n".join(lines)


def find_logs(inputs: Sequence[str], *, exclude: Location | None = None) -> list[Location]:
    """Files as given, folders searched for logs (MCAP, ROS 1 bags, .db3, rosbag2 folders), globs;
    URLs of objects and prefixes in object storage (searched alike); nothing under ``exclude``
    (the dataset being written, which holds annotated MCAPs)."""
    found: list[Location] = []
    for item in inputs:
        location = as_location(item)
        if isinstance(location, ObjectUrl):
            found += _objects_in(location, exclude)
            continue
        matches = [Path(m) for m in sorted(glob.glob(item))] if glob.has_magic(item) else [Path(item)]
        if not matches:
            raise InputNotFoundError(f"{item}: no file matches")
        for path in matches:
            if not path.exists():
                raise InputNotFoundError(f"{path}: log not found")
            found += _logs_in(path) if path.is_dir() and not (path / "metadata.yaml").exists() else [path]
    # realpath, unlike Path.resolve, does not raise on a symlink loop (the lock says what it is)
    skip = Path(os.path.realpath(exclude)) if isinstance(exclude, Path) else None
    resolved = dict.fromkeys(p if isinstance(p, ObjectUrl) else Path(os.path.realpath(p)) for p in found)
    unique = [p for p in resolved if skip is None or isinstance(p, ObjectUrl) or not p.is_relative_to(skip)]
    if not unique:
        raise InputNotFoundError(f"no logs found in {', '.join(inputs)}")
    return unique


def _objects_in(url: ObjectUrl, exclude: Location | None) -> list[Location]:
    """An object as given; under a prefix, its logs: MCAP, .bag and .db3 objects, and rosbag2
    folders (a prefix with a ``metadata.yaml``), none under the dataset's own prefix."""
    if not is_folder(url):
        return [url]
    skip = exclude if isinstance(exclude, ObjectUrl) else None
    keys = [u for u, _ in list_prefix(url) if skip is None or not u.within(skip)]
    bags = {k.parent.url for k in keys if k.name == "metadata.yaml"}
    logs: list[Location] = [ObjectUrl(b) for b in sorted(bags)]
    for key in keys:
        inside_bag = any(key.url.startswith(b) for b in bags)
        if key.suffix in LOG_SUFFIXES and not inside_bag:
            logs.append(key)
    return logs


def _logs_in(folder: Path) -> list[Path]:
    logs = []
    for path in sorted(folder.rglob("*")):
        if path.is_dir() and (path / "metadata.yaml").exists():
            logs.append(path)
        elif path.is_file() and path.suffix in LOG_SUFFIXES and not any(p in logs for p in path.parents):
            logs.append(path)
    return logs


def run_label_job(
    job: LabelJob,
    *,
    backend: Callable[[list[LogTask]], Iterator[LogResult]] | None = None,
    on_result: Callable[[LogResult, int, int], None] | None = None,
) -> LabelReport:
    """Label every log not yet done; ``backend`` maps tasks to results (default: in-process).

    The dataset is locked for the whole run: a second run on it is refused at once.

    Args:
        job: The logs, the dataset and its configuration.
        backend: Runs the logs' tasks and yields their results (:func:`in_process`,
            :func:`worker_processes`, :func:`ray_tasks`); None: one after the other in this process.
        on_result: Told ``(result, done, total)`` after each log: its result, the logs done so far
            and the logs this run labels.

    Returns:
        Each labelled log's result (a failed log is a result, not an error) and the logs skipped,
        labelled already.

    Raises:
        InputNotFoundError: An input matches no log, or no log is found.
        UsageError: Two logs share a name in the dataset; the dataset is not a folder, is locked by
            another run or has an unreadable ``job.json``; or it was made with another configuration
            and ``job.overwrite`` is False.
        OutputExistsError: A folder that is no dataset yet holds a name the job would write.
    """
    logs = find_logs(job.inputs, exclude=job.dataset)
    stems = _stems(logs)
    store: DatasetStore = (
        ObjectDataset(job.dataset) if isinstance(job.dataset, ObjectUrl) else LocalDataset(job.dataset)
    )
    with store.lock():
        return _run(job, store, logs, stems, backend=backend, on_result=on_result)


def _run(
    job: LabelJob,
    store: DatasetStore,
    logs: list[Location],
    stems: list[str],
    *,
    backend: Callable[[list[LogTask]], Iterator[LogResult]] | None,
    on_result: Callable[[LogResult, int, int], None] | None,
) -> LabelReport:
    state = _open_job(job, store)
    report = LabelReport()
    tasks = []
    for log, stem in zip(logs, stems, strict=True):
        entry = state["logs"].get(stem)
        if entry is not None and entry["status"] == "done":
            report.skipped.append(stem)
            continue
        # what an earlier run published for this log stays recorded: it may be replaced
        outputs = owned(stem, entry) if entry is not None else []
        state["logs"][stem] = {"path": str(log), "status": "pending", "outputs": outputs}
        tasks.append(
            LogTask(
                log,
                stem,
                store.staging(stem),
                job.preset,
                job.prompts,
                job.weights,
                job.device,
                job.formats,
                job.every_s,
                job.stride,
                job.camera,
                job.lidar,
                job.lidar_max_gap_ms,
                dataset_url=store.dataset_url,
            )
        )
    _write_job(store, state)
    _write_classes(store, job.prompts)
    if "yolo" in job.formats:  # Ultralytics' dataset file, beside images/ and labels/
        store.write_text("data.yaml", data_yaml(job.prompts.class_names))
    if "labelstudio" in job.formats:  # the project's labeling config, for every log's tasks
        store.write_text("label_studio.xml", labeling_config(job.prompts))
    run = backend or (lambda ts: (label_log(t) for t in ts))
    for done, labelled in enumerate(run(tasks), start=1):
        entry = state["logs"][labelled.stem]
        result = _publish(store, labelled, entry, lambda: _write_job(store, state))
        entry.update(
            status=result.status,
            frames=result.frames,
            seconds=round(result.seconds, 2),
            error=result.error,
            warnings=list(result.warnings),
        )
        _write_job(store, state)
        report.results[result.stem] = result
        if on_result is not None:
            on_result(result, done, len(tasks))
    _write_manifest(store, state)
    store.finish()
    return report


def _stems(logs: list[Location]) -> list[str]:
    """Each log's name in the dataset: a safe file-name component, unique even where the file
    system ignores case (``Run`` and ``run`` would share a folder there)."""
    stems = [safe_stem(p.name.removesuffix(p.suffix) if _is_file(p) else p.name) for p in logs]
    seen: dict[str, Location] = {}
    for log, stem in zip(logs, stems, strict=True):
        other = seen.setdefault(stem.casefold(), log)
        if other != log:
            raise UsageError(
                f"{other} and {log} share the name {stem!r} in the dataset (logs are keyed by name); "
                "rename one"
            )
    return stems


def _is_file(log: Location) -> bool:
    return not log.is_prefix if isinstance(log, ObjectUrl) else log.is_file()


def _open_job(job: LabelJob, store: DatasetStore) -> dict:
    path = f"{str(job.dataset).rstrip('/')}/job.json"
    fresh = {
        "software_version": software_version(),
        "config_hash": job.config_hash(),
        "config": job.config(),
        "logs": {},
    }
    text = store.read_text("job.json")
    if text is None:
        store.check_new()
        return fresh
    try:
        state = json.loads(text)
    except ValueError as err:
        raise UsageError(
            f"{path}: not a readable job file ({err}); move the dataset away or use another `dataset`"
        ) from err
    if not isinstance(state, dict) or not isinstance(state.get("logs"), dict):
        raise UsageError(f"{path}: not a label job file; move the dataset away or use another `dataset`")
    if state.get("config_hash") == job.config_hash():
        return state
    if not job.overwrite:
        raise UsageError(
            f"{path}: the dataset was made with another configuration (hash {state.get('config_hash')}, "
            f"now {job.config_hash()}); use `overwrite` to relabel it, or another `dataset`"
        )
    # --overwrite removes what job.json records as the job's own, never the whole folder's names:
    # the dataset may sit in a folder with the user's files (-o .)
    store.reset(state["logs"])
    return fresh


def _publish(store: DatasetStore, result: LogResult, entry: dict, save: Callable[[], None]) -> LogResult:
    """Move a finished log into place; a target the job did not write fails the log, not the job."""
    if result.status != "done":
        return result
    try:
        store.publish(result.stem, entry, result.outputs, save)
    except OutputExistsError as err:
        return dataclasses.replace(result, status="failed", error=str(err))
    return result


def _write_job(store: DatasetStore, state: dict) -> None:
    store.write_text("job.json", json.dumps(state, indent=2, sort_keys=True))


def _write_manifest(store: DatasetStore, state: dict) -> None:
    rows = []
    for stem in sorted(s for s, e in state["logs"].items() if e["status"] == "done"):
        part = store.read_text(f".job/manifest/{stem}.jsonl")
        if part is not None:
            rows += part.splitlines()
    store.write_text("manifest.jsonl", "".join(r + "\n" for r in rows))


def _write_classes(store: DatasetStore, prompts: PromptSet) -> None:
    classes = [
        {
            "id": i + 1,
            "name": c.name,
            "color": list(c.color),
            "prompts": list(c.positives),
            "negatives": list(c.negatives),
            "threshold": c.threshold,
        }
        for i, c in enumerate(prompts.classes)
    ]
    doc = {"background_id": BACKGROUND_ID, "ignore_id": IGNORE_ID, "classes": classes}
    store.write_text("classes.json", json.dumps(doc, indent=2))
    lines = ["# label:color_rgb:parts:actions", "background:0,0,0::"]
    lines += [f"{c.name}:{','.join(map(str, c.color))}::" for c in prompts.classes]
    store.write_text("labelmap.txt", "\n".join(lines) + "\n")
