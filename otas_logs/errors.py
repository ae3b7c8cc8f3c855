"""The one exception hierarchy of otas-logs.

Every error a user can cause derives from :class:`OtasError`. Messages name the file, topic or
value involved, and a setting to change by its argument or field name between backticks
(```stride``` 0, ```camera='all'```); the CLI prints ``error: <message>`` with those names as its
flags (``--stride 0``, :mod:`otas_logs.cli.flags`), and exits with
2 for a :class:`UsageError` (bad arguments, missing paths, refused overwrites) and 1 for the others
(unreadable logs, failed decoding, model problems).
"""

from __future__ import annotations

__all__ = [
    "ImageSizeError",
    "InputLogError",
    "InputNotFoundError",
    "JobFailedError",
    "ModelLoadError",
    "NotAnnotatedError",
    "OtasError",
    "OutputError",
    "OutputExistsError",
    "PipelineConfigError",
    "ResourceError",
    "SchemaError",
    "ShapeError",
    "UsageError",
    "described",
    "one_line",
    "shown",
]


class OtasError(Exception):
    """Base of every error otas-logs raises on purpose."""


class UsageError(OtasError):
    """A command was called with arguments that cannot work (the CLI exits with 2)."""


class OutputExistsError(UsageError):
    """An output path exists and ``--overwrite`` was not given."""


class OutputError(OtasError):
    """An output cannot be written: a folder without write permission, a full disk, a file-size
    limit."""


class InputNotFoundError(UsageError):
    """An input path given on the command line does not exist."""


class InputLogError(OtasError):
    """A log file or folder cannot be read: empty, corrupt or of an unknown format."""


class NotAnnotatedError(InputLogError):
    """An MCAP without the ``/otas/tokens`` an ``otas-logs annotate`` run writes (tune, prompt)."""


class SchemaError(OtasError):
    """A message definition is missing or a message cannot be decoded or encoded with it."""


class ImageSizeError(SchemaError):
    """A compressed image's header declares a size it may not be decoded at; frame readers skip the
    frame and count it under :attr:`reason`."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


def shown(value: object, limit: int = 80) -> str:
    """A value read from a file, for a one-line message: its repr (which escapes newlines and
    terminal controls), cut short (a damaged record may hold megabytes)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def described(value: object, limit: int = 60) -> str:
    """A wrong value read from a file, for a message: its type and :func:`shown`."""
    return f"{type(value).__name__} {shown(value, limit)}"


def one_line(err: BaseException) -> str:
    """A third-party error's text on one line (YAML and OpenCV errors span several)."""
    return " ".join(str(err).split()) or type(err).__name__


class ShapeError(OtasError):
    """An array does not have the shape a function expects."""

    def __init__(self, name: str, expected: str, actual: tuple[int, ...]) -> None:
        super().__init__(f"{name}: expected shape {expected}, got {tuple(actual)}")
        self.expected = expected
        self.actual = tuple(actual)


class ModelLoadError(OtasError):
    """Model weights or architectures cannot be loaded."""


class PipelineConfigError(UsageError):
    """A preset or classes file is invalid (unknown keys, bad values)."""


class ResourceError(OtasError):
    """The work would not fit the device's memory; the message says what to change."""


class JobFailedError(OtasError):
    """A job over many inputs finished, but some of them failed (each recorded with its error)."""
