"""Remote logs that cannot be read by range, copied to a temporary local file first.

rosbags opens ROS 1 bags and SQLite ``.db3`` files by path (SQLite and its index reads want a
real file), so such a log in object storage is downloaded whole into one temporary folder of
this process. The folder is removed when the command ends: on success, on an error, on Ctrl-C
and on SIGTERM (the CLI turns signals into exceptions) and at interpreter exit; only SIGKILL
leaves it, in the system's temporary folder.
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
import threading
from pathlib import Path

from otas_logs.storage.filesystems import filesystem, storage_errors
from otas_logs.storage.objects import list_prefix
from otas_logs.storage.urls import ObjectUrl

__all__ = ["release_staged", "stage"]

_lock = threading.Lock()
_folder: Path | None = None
_staged: dict[str, Path] = {}


def stage(url: ObjectUrl, *, folder: bool = False) -> Path:
    """A local copy of the object ``url`` (with ``folder``, of every object under the prefix),
    made once per process; removed by :func:`release_staged` or at exit.

    Raises:
        InputNotFoundError: When the object does not exist.
        InputLogError: When it cannot be read.
    """
    with _lock:
        known = _staged.get(url.url)
        if known is not None:
            return known
        where = Path(tempfile.mkdtemp(dir=_root(), prefix="log-"))
        local = where / (url.name or "log")
        fs = filesystem(url)
        if folder:
            prefix = url.key.rstrip("/") + "/"
            for member, _ in list_prefix(url):
                target = local / member.key[len(prefix) :]
                target.parent.mkdir(parents=True, exist_ok=True)
                with storage_errors(member):
                    fs.get_file(member.fs_path, str(target))
        else:
            with storage_errors(url):
                fs.get_file(url.fs_path, str(local))
        _staged[url.url] = local
        return local


def release_staged() -> None:
    """Remove every staged copy (the command is done with them)."""
    global _folder  # noqa: PLW0603
    with _lock:
        if _folder is not None:
            shutil.rmtree(_folder, ignore_errors=True)
        _folder = None
        _staged.clear()


def _root() -> Path:
    global _folder  # noqa: PLW0603
    if _folder is None:
        _folder = Path(tempfile.mkdtemp(prefix="otas-logs-staged-"))
        atexit.register(release_staged)
    return _folder
