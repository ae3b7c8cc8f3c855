"""A label dataset in object storage (``label -o s3://bucket/dataset/``): the local layout, as keys.

Object storage has no rename and no lock, so:

- **A log's commit point** is its entry in ``job.json`` marked ``done``. Its worker uploads every
  file of the log (each key a single complete PUT or multipart upload), deletes the log's keys
  an earlier, interrupted attempt left that this one did not write, and uploads its manifest
  part ``.job/manifest/<stem>.jsonl`` last; only then does the driver mark it done. A run that
  stops before that relabels the log when resumed, writing the same keys again.
- **One run at a time**: the driver creates ``.label.lock`` with a conditional PUT
  (``If-None-Match: *``), so of two runs starting together one gets it. The lock is a lease: it
  names its run and expiry and is renewed every minute; a run that finds an expired one (its
  run was killed) takes it over. Lease times are wall-clock time: they are about the job, not
  the log.
- **Nothing outside the job's keys is deleted**: only the layout keys of the dataset's own logs
  (``images/<stem>/...``, the lock, ``job.json``), never another key under the prefix. Uploads
  to the layout's keys that a run killed outright (SIGKILL) began and never completed are
  aborted when the next run takes the lock.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import socket
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from otas_logs.errors import OutputExistsError, UsageError
from otas_logs.jobs.label_dataset import DATASET_NAMES, owned
from otas_logs.storage.filesystems import filesystem, storage_errors
from otas_logs.storage.urls import ObjectUrl

__all__ = ["LEASE_S", "ObjectDataset", "upload_staged_log"]

LEASE_S = 600.0  # a lock not renewed for this long belongs to a run that is gone
_RENEW_S = 60.0
LOCK_NAME = ".label.lock"


class ObjectDataset:
    """The dataset under the prefix ``url`` (``s3://bucket/dataset/``)."""

    def __init__(self, url: ObjectUrl) -> None:
        self.url = url if url.key.endswith("/") else ObjectUrl(url.url.rstrip("/") + "/")
        self._fs = filesystem(self.url)

    def __str__(self) -> str:
        return str(self.url)

    def path(self, rel: str) -> str:
        """The fsspec path of ``rel`` (``bucket/dataset/rel``)."""
        return (self.url / rel).fs_path

    def read_text(self, rel: str) -> str | None:
        """The key's text; None when it does not exist."""
        with storage_errors(self.url / rel):
            try:
                return bytes(self._fs.cat_file(self.path(rel))).decode("utf-8")
            except FileNotFoundError:
                return None

    def write_text(self, rel: str, text: str) -> None:
        """One PUT: readers see the old object or the new one, never part of one."""
        with storage_errors(self.url / rel, writing=True):
            self._fs.pipe_file(self.path(rel), text.encode("utf-8"))

    def keys(self, rel: str = "") -> list[str]:
        """Every key under ``rel`` (a prefix) or that is ``rel``, relative to the dataset."""
        root = self.path("").rstrip("/") + "/"
        with storage_errors(self.url / rel):
            self._fs.invalidate_cache()
            found = self._fs.find(self.path(rel)) if rel else self._fs.find(root)
        keys = (k[len(root) :] for k in found if k.startswith(root))
        # `rel` as a path: images/run holds images/run/..., never images/run2/...
        return sorted(k for k in keys if not rel or k == rel or k.startswith(rel.rstrip("/") + "/"))

    def remove(self, rels: Iterable[str]) -> None:
        """Delete the keys ``rels`` name, each a key or a prefix (a folder of the layout)."""
        keys = [k for rel in rels for k in self.keys(rel)]
        if keys:
            with storage_errors(self.url, writing=True):
                self._fs.rm([self.path(k) for k in keys])

    # -- the store interface of label.py (as label_dataset.LocalDataset) ------------------------
    @property
    def dataset_url(self) -> str | None:
        return self.url.url

    def staging(self, stem: str) -> Path:
        """Unused: a log is staged in a temporary folder where its worker runs."""
        return Path(stem)

    def publish(self, stem: str, entry: dict, outputs: tuple[str, ...], save: Callable[[], None]) -> None:
        """Record what the worker uploaded (``outputs``): the log's commit point is ``save``."""
        entry["outputs"] = sorted(set(owned(stem, entry)) | set(outputs))
        save()

    def reset(self, logs: dict) -> None:
        """``overwrite``: delete every log's recorded keys and the manifest, nothing else."""
        self.remove([rel for stem, entry in logs.items() for rel in owned(stem, entry)])
        self.remove(["manifest.jsonl"])

    def finish(self) -> None:
        """Nothing to tidy: no staging folder under the prefix."""

    def check_new(self) -> None:
        """A prefix without ``job.json`` holding a name the job writes is not a dataset: refuse it."""
        held = self.keys()
        for name in DATASET_NAMES:
            if any(k == name or k.startswith(name + "/") for k in held):
                raise OutputExistsError(
                    f"{self.url / name}: exists, and {self.url} has no job.json (not a label dataset); "
                    "move it away or use another `dataset`"
                )

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """The dataset's lease for the whole run (see the module)."""
        token = secrets.token_hex(8)
        self._take(token)
        self._abort_orphaned_uploads()
        stop = threading.Event()
        renewer = threading.Thread(
            target=self._renew, args=(token, stop), name="otas-label-lease", daemon=True
        )
        renewer.start()
        try:
            yield
        finally:
            stop.set()
            renewer.join(timeout=10)
            with contextlib.suppress(Exception):
                if self._holder() == token:
                    self._fs.rm(self.path(LOCK_NAME))

    def _abort_orphaned_uploads(self) -> None:
        """Multipart uploads to the layout's keys that an earlier run, killed outright, began and
        never finished (only the lease holder writes here, so none is in flight)."""
        if self.url.protocol != "s3":
            return  # gs:// has no multipart uploads to leave behind
        bucket, _, prefix = self.path("").partition("/")
        with storage_errors(self.url, writing=True):
            uploads = self._fs.call_s3("list_multipart_uploads", Bucket=bucket, Prefix=prefix).get(
                "Uploads", []
            )
            for upload in uploads:
                rel = upload["Key"][len(prefix) :]
                if rel.split("/", 1)[0] in DATASET_NAMES or rel in ("job.json", LOCK_NAME):
                    self._fs.call_s3(
                        "abort_multipart_upload",
                        Bucket=bucket,
                        Key=upload["Key"],
                        UploadId=upload["UploadId"],
                    )

    def _lease(self, token: str) -> bytes:
        host, pid, expires = socket.gethostname(), os.getpid(), time.time() + LEASE_S
        body = {"run": token, "host": host, "pid": pid, "expires_unix_s": expires}
        return json.dumps(body).encode()

    def _take(self, token: str) -> None:
        for _ in range(2):
            if self._create_lock(token):
                return
            held = self._read_lease()
            if held is not None and held.get("expires_unix_s", 0) > time.time():
                raise UsageError(
                    f"{self.url}: another label run is writing this dataset (host {held.get('host')}, "
                    f"pid {held.get('pid')}); wait for it or use another `dataset`"
                )
            with contextlib.suppress(FileNotFoundError):  # expired: its run is gone
                self._fs.rm(self.path(LOCK_NAME))
        raise UsageError(f"{self.url}: another label run took the dataset's lock at the same time")

    def _create_lock(self, token: str) -> bool:
        """Whether the conditional PUT of the lock succeeded (False: a lock is there)."""
        with storage_errors(self.url / LOCK_NAME, writing=True):
            try:
                with self._fs.open(self.path(LOCK_NAME), "xb") as out:
                    out.write(self._lease(token))
            except FileExistsError:  # If-None-Match refused: another run holds it
                return False
        return True

    def _read_lease(self) -> dict | None:
        text = self.read_text(LOCK_NAME)
        try:
            held = json.loads(text) if text is not None else None
        except ValueError:
            return {}  # not ours to read: treated as expired
        return held if isinstance(held, dict) else {}

    def _holder(self) -> str | None:
        held = self._read_lease()
        return None if held is None else held.get("run")

    def _renew(self, token: str, stop: threading.Event) -> None:
        while not stop.wait(_RENEW_S):
            with contextlib.suppress(Exception):  # a missed renewal is retried; the lease is 10 of them
                self._fs.pipe_file(self.path(LOCK_NAME), self._lease(token))


def upload_staged_log(dataset_url: str, stem: str, staging: Path, layout: tuple[str, ...]) -> tuple[str, ...]:
    """Upload a labelled log's staging folder into the dataset; runs where the log was labelled.

    ``layout`` is the log's paths relative to the dataset (its manifest part last); each is read
    from ``staging`` (the manifest part as ``manifest.jsonl``). Keys under the log's own paths
    that this upload did not write (left by an interrupted attempt) are deleted before the
    manifest part is written.

    Returns:
        The layout paths written.
    """
    dataset = ObjectDataset(ObjectUrl(dataset_url))
    written: list[str] = []
    sources, targets = [], []
    for rel in layout[:-1]:
        source = staging / rel
        if source.is_dir():
            files = sorted(p for p in source.rglob("*") if p.is_file())
            sources += [str(p) for p in files]
            targets += [dataset.path(f"{rel}/{p.relative_to(source).as_posix()}") for p in files]
        elif source.is_file():
            sources.append(str(source))
            targets.append(dataset.path(rel))
        else:
            continue
        written.append(rel)
    with storage_errors(dataset.url, writing=True):
        if sources:
            dataset._fs.put(sources, targets)  # concurrent PUTs, each object whole
    uploaded = set(targets)
    stale = [k for rel in layout[:-1] for k in dataset.keys(rel) if dataset.path(k) not in uploaded]
    dataset.remove(stale)
    manifest = staging / "manifest.jsonl"
    if manifest.is_file():
        dataset.write_text(layout[-1], manifest.read_text(encoding="utf-8"))
        written.append(layout[-1])
    return tuple(written)
