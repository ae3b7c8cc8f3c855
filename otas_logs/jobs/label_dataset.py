"""The dataset folder of ``otas-logs label``: its lock, the paths the job owns, atomic writes, publishing.

Nothing here deletes a path the job did not write. A log's outputs are the layout paths under its
(safe) name that ``job.json`` records as published; ``--overwrite`` removes those and nothing
else, and a folder holding the dataset's names without a ``job.json`` is refused, not written
over. Replaced copies are moved into the log's staging folder and deleted with it.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import os
import secrets
import shutil
import unicodedata
from collections.abc import Callable, Iterator
from pathlib import Path

from otas_logs.errors import OtasError, OutputExistsError, UsageError

__all__ = [
    "DATASET_NAMES",
    "LOCK_NAME",
    "LocalDataset",
    "check_new_dataset",
    "dataset_lock",
    "is_safe_stem",
    "log_paths",
    "owned",
    "publish",
    "reset",
    "safe_stem",
    "write_atomic",
]

_UNSAFE = set('/\\:*?"<>|')  # path separators and what Windows file systems refuse
_MAX_STEM_BYTES = 200  # room for the suffixes (".jsonl") under the usual 255-byte name limit


def safe_stem(name: str) -> str:
    """A log's name as one portable file-name component: unsafe and control characters and leading
    dots (``.``, ``..``, hidden names) become ``_``; a long name is cut and given a hash."""
    stem = "".join("_" if c in _UNSAFE or unicodedata.category(c)[0] == "C" else c for c in name)
    dots = len(stem) - len(stem.lstrip("."))
    stem = "_" * dots + stem[dots:] or "_"
    if len(stem.encode("utf-8")) > _MAX_STEM_BYTES:
        digest = hashlib.sha256(name.encode("utf-8", "surrogatepass")).hexdigest()[:12]
        stem = stem.encode("utf-8")[: _MAX_STEM_BYTES - 13].decode("utf-8", "ignore") + "-" + digest
    return stem


def is_safe_stem(stem: str) -> bool:
    return safe_stem(stem) == stem


LOCK_NAME = ".label.lock"
_KINDS = ("images", "masks", "coco", "annotated", "contact_sheets", "lidar", "labels", "cvat", "label_studio")
# every name a label job writes at the top of its dataset (besides job.json and the lock)
DATASET_NAMES = (
    *_KINDS,
    ".staging",
    ".job",
    "classes.json",
    "labelmap.txt",
    "manifest.jsonl",
    "data.yaml",
    "label_studio.xml",
)


@contextlib.contextmanager
def dataset_lock(dataset: Path) -> Iterator[None]:
    """Held for a whole run, so a second run on the dataset is refused at once.

    ``flock`` locks die with their process: a crashed run leaves no stale lock. The lock file
    stays: unlinking it would let a waiting run and a new one lock two different files.
    """
    if os.path.lexists(dataset) and not dataset.is_dir():
        link = " (a symlink loop, or a link to nothing)" if dataset.is_symlink() else ""
        raise UsageError(f"{dataset}: the dataset must be a folder{link}")
    try:
        dataset.mkdir(parents=True, exist_ok=True)
        fd = os.open(dataset / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as err:
        raise UsageError(f"{dataset}: cannot create the dataset folder or its lock ({err.strerror})") from err
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as err:
            raise UsageError(
                f"{dataset}: another label run is writing this dataset; wait for it or use another `dataset`"
            ) from err
        except OSError as err:
            raise UsageError(f"{dataset}: cannot lock the dataset ({err.strerror})") from err
        yield
    finally:
        os.close(fd)


def check_new_dataset(dataset: Path) -> None:
    """A folder without ``job.json`` is not a dataset yet: refuse it if it holds a name the job
    would write (a user's ``images/`` or ``classes.json``, a dataset whose job.json was removed)."""
    for name in DATASET_NAMES:
        if os.path.lexists(dataset / name):
            raise OutputExistsError(
                f"{dataset / name}: exists, and {dataset} has no job.json (not a label dataset); "
                "move it away or use another `dataset`"
            )


def log_paths(stem: str) -> tuple[str, ...]:
    """Where a log's outputs go, relative to the dataset."""
    return (
        f"images/{stem}",
        f"masks/{stem}",
        f"coco/{stem}.json",
        f"annotated/{stem}.mcap",
        f"contact_sheets/{stem}.png",
        f"lidar/{stem}",
        f"labels/{stem}",
        f"cvat/{stem}.xml",
        f"label_studio/{stem}.json",
        f".job/manifest/{stem}.jsonl",
    )


def owned(stem: str, entry: dict) -> list[str]:
    """The paths job.json records as this log's published outputs; only layout paths of a safe
    name count, so a damaged or hand-edited job.json cannot point anywhere else."""
    if not is_safe_stem(stem):
        return []
    layout = log_paths(stem)
    recorded = entry.get("outputs")
    if recorded is None:  # job.json of an earlier version: a log marked done wrote its layout
        return list(layout) if entry.get("status") == "done" else []
    return [p for p in recorded if p in layout]


def reset(dataset: Path, logs: dict) -> None:
    """``--overwrite``: remove every log's recorded outputs and staging folder and the manifest.

    Only what job.json records: other files in the dataset, the user's, are left alone, and the
    job's folders are removed only when that leaves them empty.
    """
    for stem, entry in logs.items():
        for rel in owned(stem, entry):
            _remove(dataset / rel)
        if is_safe_stem(stem):
            _remove(dataset / ".staging" / stem)
    _remove(dataset / "manifest.jsonl")
    for folder in (*_KINDS, ".job/manifest", ".job", ".staging"):
        with contextlib.suppress(OSError):
            (dataset / folder).rmdir()


def publish(dataset: Path, stem: str, entry: dict, save: Callable[[], None]) -> None:
    """Move a finished staging folder into the dataset.

    A target that exists is replaced only when job.json records it as this log's (an earlier
    publish that was interrupted); anything else there is not the job's and is refused with
    :class:`OutputExistsError`. The outputs are recorded (``save``) before they are moved.
    """
    staging = dataset / ".staging" / stem
    moves = [(staging / _staged(rel), dataset / rel) for rel in log_paths(stem)]
    moves = [(source, target) for source, target in moves if source.exists()]
    mine = set(owned(stem, entry))
    for _, target in moves:
        if os.path.lexists(target) and _rel(dataset, target) not in mine:
            raise OutputExistsError(f"{target}: exists and was not written by this job; move it away")
    entry["outputs"] = sorted(mine | {_rel(dataset, target) for _, target in moves})
    save()
    replaced = staging / ".replaced"
    for i, (source, target) in enumerate(moves):
        target.parent.mkdir(parents=True, exist_ok=True)
        if os.path.lexists(target):
            replaced.mkdir(exist_ok=True)
            os.replace(target, replaced / str(i))
        os.replace(source, target)
    shutil.rmtree(staging)


class LocalDataset:
    """The dataset folder on disk: what ``label.py`` reads and writes, as ``ObjectDataset`` has it."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder

    def __str__(self) -> str:
        return str(self.folder)

    dataset_url: str | None = None

    def lock(self) -> contextlib.AbstractContextManager[None]:
        return dataset_lock(self.folder)

    def read_text(self, rel: str) -> str | None:
        path = self.folder / rel
        if not path.exists():
            return None
        try:
            return path.read_text(encoding="utf-8")
        except (OSError, ValueError) as err:
            raise UsageError(
                f"{path}: not a readable job file ({err}); move the dataset away or use another `dataset`"
            ) from err

    def write_text(self, rel: str, text: str) -> None:
        write_atomic(self.folder / rel, text)

    def check_new(self) -> None:
        check_new_dataset(self.folder)

    def reset(self, logs: dict) -> None:
        reset(self.folder, logs)

    def staging(self, stem: str) -> Path:
        # absolute: a worker process (or Ray's) may run in another folder than ours
        return Path(os.path.abspath(self.folder)) / ".staging" / stem

    def publish(self, stem: str, entry: dict, outputs: tuple[str, ...], save: Callable[[], None]) -> None:
        del outputs  # what the staging folder holds is what is moved
        publish(self.folder, stem, entry, save)

    def finish(self) -> None:
        with contextlib.suppress(OSError):
            (self.folder / ".staging").rmdir()


def write_atomic(path: Path, text: str) -> None:
    """Write a temporary beside ``path`` and rename it over: readers see the old file or the new
    one, and a failed write (disk full, a file-size limit) leaves neither half a file nor the
    temporary. The temporary's name is new (O_EXCL), so it never replaces another file."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.partial")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # mode as umask says
    except OSError as err:
        raise OtasError(f"{path}: cannot write ({err.strerror or err})") from err
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as out:
            out.write(text)
        os.replace(tmp, path)
    except BaseException as err:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(err, OSError):
            raise OtasError(f"{path}: cannot write ({err.strerror or err})") from err
        raise


def _staged(rel: str) -> str:
    return "manifest.jsonl" if rel.startswith(".job/") else rel


def _rel(dataset: Path, path: Path) -> str:
    return path.relative_to(dataset).as_posix()


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink(missing_ok=True)
