"""Outputs written to object storage: the object appears only once it is complete.

An output is written to a local temporary file first (the writers seek, and rerun's recording
wants a path), then uploaded as one multipart upload that is completed last. If the job or the
upload fails, or a signal ends the command, the upload is aborted and nothing appears under the
key. Without overwriting, the upload is conditional (``If-None-Match: *``): an object that
appeared meanwhile (another run) is not replaced, and this run fails saying so.
"""

from __future__ import annotations

import contextlib
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from otas_logs.errors import OutputError, OutputExistsError, UsageError
from otas_logs.storage.filesystems import filesystem, storage_errors
from otas_logs.storage.objects import exists, is_folder
from otas_logs.storage.urls import ObjectUrl

__all__ = ["check_remote_output", "remote_output", "upload_file"]

_PART_BYTES = 16 << 20


def check_remote_output(url: ObjectUrl, *, overwrite: bool) -> None:
    """Refuse an output URL that names a prefix, or an object that exists (unless ``overwrite``)."""
    if url.protocol in ("http", "https"):
        raise UsageError(f"{url}: outputs are written to s3:// or gs://, not to a web server")
    if url.is_prefix or is_folder(url):
        raise UsageError(f"{url}: output URL names a prefix (a folder), not an object")
    if not overwrite and exists(url):
        raise OutputExistsError(f"{url}: output exists (use `overwrite` to replace it)")


@contextlib.contextmanager
def remote_output(url: ObjectUrl, *, overwrite: bool = False) -> Iterator[Path]:
    """Yield a local temporary path; upload it to ``url`` when the block succeeds.

    Raises:
        UsageError: ``url`` names a prefix or a web server.
        OutputExistsError: The object exists (or appeared meanwhile) and ``overwrite`` is False.
        OutputError: The store refuses the upload.
    """
    check_remote_output(url, overwrite=overwrite)
    folder = Path(tempfile.mkdtemp(prefix="otas-logs-upload-"))
    try:
        temporary = folder / (url.name or "output")
        yield temporary
        if not temporary.is_file():
            raise OutputError(f"{url}: nothing was written to upload")
        upload_file(temporary, url, overwrite=overwrite)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def upload_file(local: Path, url: ObjectUrl, *, overwrite: bool) -> None:
    """Upload ``local`` to ``url`` whole or not at all (see the module)."""
    fs = filesystem(url)
    mode = "wb" if overwrite else "xb"
    with storage_errors(url, writing=True):
        try:
            remote = fs.open(url.fs_path, mode, autocommit=False, block_size=_PART_BYTES)
        except FileExistsError as err:
            raise OutputExistsError(f"{url}: output exists (use `overwrite` to replace it)") from err
        try:
            with open(local, "rb") as source:
                shutil.copyfileobj(source, remote, _PART_BYTES)
            remote.close()  # uploads the last part; the upload is completed by commit() alone
            remote.commit()
        except BaseException as err:
            with contextlib.suppress(Exception):
                remote.discard()
            if isinstance(err, FileExistsError):  # If-None-Match refused: written meanwhile
                raise OutputExistsError(
                    f"{url}: output exists (another run wrote it meanwhile?): not replaced"
                ) from err
            raise
