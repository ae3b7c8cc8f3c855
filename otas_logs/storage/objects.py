"""Objects as the readers see them: open for reading, size, existence, a prefix's listing."""

from __future__ import annotations

from pathlib import Path
from typing import IO, cast

from otas_logs.storage.filesystems import filesystem, storage_errors
from otas_logs.storage.ranged import RangedObject
from otas_logs.storage.urls import Location, ObjectUrl

__all__ = ["exists", "is_folder", "list_prefix", "open_bytes", "read_head", "size_of"]


def open_bytes(location: Location) -> IO[bytes]:
    """``location`` open for binary reading: a local file, or a remote object read by range.

    Args:
        location: A local path or an object's URL.

    Returns:
        A seekable binary file (a :class:`~otas_logs.storage.ranged.RangedObject` for a URL).

    Raises:
        InputNotFoundError: A remote object that does not exist.
        InputLogError: One that cannot be read (access denied, no credentials, network).
    """
    if isinstance(location, Path):
        return open(location, "rb")
    return cast(IO[bytes], RangedObject(location, size_of(location)))


def size_of(location: Location) -> int:
    """The size in bytes."""
    if isinstance(location, Path):
        return location.stat().st_size
    with storage_errors(location):
        info = filesystem(location).info(location.fs_path)
    if info.get("type") == "directory":
        raise IsADirectoryError(str(location))
    return int(info["size"])


def read_head(url: ObjectUrl, size: int) -> bytes:
    """The first ``size`` bytes of an object (one range request)."""
    with storage_errors(url):
        return bytes(filesystem(url).cat_file(url.fs_path, start=0, end=size))


def exists(url: Location) -> bool:
    """Whether a file or folder, an object or a non-empty prefix is there."""
    if isinstance(url, Path):
        return url.exists()
    with storage_errors(url):
        return bool(filesystem(url).exists(url.fs_path))


def is_folder(url: ObjectUrl) -> bool:
    """Whether ``url`` names a prefix with objects under it (not an object)."""
    if url.protocol in ("http", "https"):
        return False  # a web server lists nothing: an http URL names one file
    with storage_errors(url):
        fs = filesystem(url)
        return bool(fs.isdir(url.fs_path))


def list_prefix(url: ObjectUrl) -> list[tuple[ObjectUrl, int]]:
    """Every object under the prefix ``url`` (at any depth), with its size, sorted by key."""
    with storage_errors(url):
        found = filesystem(url).find(url.fs_path.rstrip("/") + "/", detail=True)
    scheme = url.scheme
    return [(ObjectUrl(f"{scheme}://{key}"), int(info["size"])) for key, info in sorted(found.items())]
