"""Recognise a log's container format from its first bytes (never from its file name alone)."""

from __future__ import annotations

import enum
import errno
import os
import stat
from pathlib import Path

from otas_logs.errors import InputLogError, InputNotFoundError
from otas_logs.storage.objects import exists, is_folder, read_head, size_of
from otas_logs.storage.urls import Location, ObjectUrl

__all__ = ["LogFormat", "detect_log_format", "require_log_path"]

MCAP_MAGIC = b"\x89MCAP0\r\n"
ROSBAG1_MAGIC = b"#ROSBAG V2.0\n"
SQLITE_MAGIC = b"SQLite format 3\x00"


class LogFormat(str, enum.Enum):
    """A log's container format; the value is its name in summaries (``LogSummary.format``).

    Attributes:
        MCAP: An MCAP file.
        ROSBAG1: A ROS 1 bag (``#ROSBAG V2.0``).
        ROSBAG2_SQLITE: A bare rosbag2 ``.db3`` (SQLite) file.
        ROSBAG2_FOLDER: A rosbag2 bag folder with ``metadata.yaml`` (sqlite3 or mcap storage).
    """

    MCAP = "mcap"
    ROSBAG1 = "rosbag1"
    ROSBAG2_SQLITE = "rosbag2-sqlite3"  # a bare .db3 file
    ROSBAG2_FOLDER = "rosbag2"  # a bag folder with metadata.yaml (sqlite3 or mcap storage)


_KINDS = {
    stat.S_IFIFO: "a FIFO (named pipe)",
    stat.S_IFSOCK: "a socket",
    stat.S_IFCHR: "a character device",
    stat.S_IFBLK: "a block device",
}


def require_log_path(path: Path) -> int:
    """The mode of ``path`` if it is a regular file or a folder (through symlinks); otherwise an
    error saying what it is. Reading a FIFO or a terminal would wait forever."""
    try:
        mode = os.stat(path).st_mode
    except OSError as err:
        if err.errno == errno.ELOOP:
            raise InputLogError(f"{path}: a symlink loop (links that point back at themselves)") from err
        if err.errno in (errno.ENOENT, errno.ENOTDIR):
            if path.is_symlink():
                raise InputNotFoundError(f"{path}: a broken symlink (to {os.readlink(path)})") from err
            raise InputNotFoundError(f"{path}: no such file or directory") from err
        raise InputLogError(f"{path}: cannot be read ({err.strerror})") from err
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        raise InputLogError(f"{path}: {_KINDS.get(stat.S_IFMT(mode), 'a special file')}, not a log file")
    return mode


def detect_log_format(path: Location) -> LogFormat:
    """The format of ``path``, or a one-line error naming the path and what is wrong.

    A file is told by its first bytes, a folder by its ``metadata.yaml``.

    Args:
        path: A log file or rosbag2 bag folder (symlinks are followed), or one in object
            storage (a prefix for a folder).

    Returns:
        The container format.

    Raises:
        InputNotFoundError: When ``path`` does not exist or is a broken symlink.
        InputLogError: When it cannot be read, is not a regular file or folder, is empty or
            truncated, or is not a log of a known format.
    """
    if isinstance(path, ObjectUrl):
        return _remote_format(path)
    mode = require_log_path(path)
    if stat.S_ISDIR(mode):
        if (path / "metadata.yaml").is_file():
            return LogFormat.ROSBAG2_FOLDER
        raise InputLogError(f"{path}: a folder, but not a rosbag2 bag (no metadata.yaml in it)")
    try:
        with open(path, "rb") as stream:
            head = stream.read(len(SQLITE_MAGIC))
    except OSError as err:
        raise InputLogError(f"{path}: cannot be read ({err.strerror})") from err
    return _format_of_head(path, head)


def _remote_format(url: ObjectUrl) -> LogFormat:
    if is_folder(url):
        if exists(url / "metadata.yaml"):
            return LogFormat.ROSBAG2_FOLDER
        raise InputLogError(f"{url}: a prefix, but not a rosbag2 bag (no metadata.yaml under it)")
    size = size_of(url)
    return _format_of_head(url, read_head(url, min(size, len(SQLITE_MAGIC))) if size else b"")


def _format_of_head(path: Location, head: bytes) -> LogFormat:
    if not head:
        raise InputLogError(f"{path}: empty file")
    if head.startswith(MCAP_MAGIC):
        return LogFormat.MCAP
    if head.startswith(ROSBAG1_MAGIC):
        return LogFormat.ROSBAG1
    if head.startswith(SQLITE_MAGIC):
        return LogFormat.ROSBAG2_SQLITE
    if MCAP_MAGIC.startswith(head):
        raise InputLogError(f"{path}: truncated MCAP file ({len(head)} bytes, shorter than its header)")
    raise InputLogError(f"{path}: not an MCAP file or ROS bag (unrecognised first bytes {head[:8]!r})")
