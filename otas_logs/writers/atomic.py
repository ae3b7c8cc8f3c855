"""Write outputs under a temporary name and rename them only once complete.

An interrupted run (exception, Ctrl-C, SIGTERM) leaves nothing under the final name, and an
existing output is never touched unless overwriting was asked for. A write the system refuses
(permissions, a full disk, a file-size limit) is one error naming the output.
"""

from __future__ import annotations

import contextlib
import errno
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from otas_logs.errors import OtasError, OutputError, OutputExistsError, UsageError
from otas_logs.sources.log_input import as_log_input
from otas_logs.storage.upload import check_remote_output, remote_output
from otas_logs.storage.urls import Location, ObjectUrl, as_location

if TYPE_CHECKING:
    from otas_logs.sources.log_input import LogInput, LogLike

__all__ = ["atomic_output", "check_job_outputs", "check_output_path", "checked_log_input"]

# what the system answers when an output cannot be written, as opposed to an unreadable input
_WRITE_ERRNOS = frozenset(
    {
        errno.EACCES,
        errno.EPERM,
        errno.EROFS,
        errno.ENOSPC,
        errno.EDQUOT,
        errno.EFBIG,
        errno.ENOTDIR,
        errno.EEXIST,
        errno.ENAMETOOLONG,
    }
)


def check_output_path(path: Location, *, overwrite: bool) -> None:
    """Refuse an existing output (unless ``overwrite``) or one that is a directory (a prefix)."""
    if isinstance(path, ObjectUrl):
        check_remote_output(path, overwrite=overwrite)
        return
    if path.is_dir():
        raise UsageError(f"{path}: output path is a directory")
    if path.exists() and not overwrite:
        raise OutputExistsError(f"{path}: output exists (use `overwrite` to replace it)")


def check_job_outputs(
    source: Location | Sequence[Location],
    outputs: Sequence[Location | None],
    *,
    overwrite: bool,
    what: str = "input log",
) -> None:
    """Before any work: no output may be an input (any part of a split log; by name, symlink or
    hard link) or another output, nor exist unless ``overwrite``. None: an output not asked for."""
    inputs = [source] if isinstance(source, (Path, ObjectUrl)) else list(source)
    named = [p for p in outputs if p is not None]
    for out in named:
        if any(_same_file(out, p) for p in inputs):
            raise UsageError(f"{out}: output would overwrite the {what}")
        check_output_path(out, overwrite=overwrite)
    for i, out in enumerate(named):
        if any(_same_file(out, other) for other in named[:i]):
            raise UsageError(f"the outputs {', '.join(map(str, named))} must name different files")


def checked_log_input(log: LogLike, outputs: Sequence[Location | None], *, overwrite: bool) -> LogInput:
    """The input log of a job writing ``outputs`` (None: not asked for), once every part exists (a
    missing one is an ``InputNotFoundError`` naming it) and no output would overwrite one."""

    checked = as_log_input(log)
    check_job_outputs(list(checked.parts), outputs, overwrite=overwrite)
    return checked


def _same_file(a: Location, b: Location) -> bool:
    if isinstance(a, ObjectUrl) or isinstance(b, ObjectUrl):
        return isinstance(a, ObjectUrl) and isinstance(b, ObjectUrl) and a.fs_path == b.fs_path
    # realpath, unlike Path.resolve, does not raise on a symlink loop
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:  # either does not exist (yet)
        return False


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike[str] | ObjectUrl, *, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` when the block succeeds.

    The temporary file is removed in any case; on failure nothing is left under ``path``. For
    an object-storage URL the temporary is local and is uploaded whole at the end (see
    :func:`~otas_logs.storage.upload.remote_output`).

    Args:
        path: The final output.
        overwrite: Replace ``path`` if it exists.

    Yields:
        The temporary path to write to (its folder exists).

    Raises:
        UsageError: ``path`` is a directory.
        OutputExistsError: ``path`` exists and ``overwrite`` is False.
        OutputError: The system refuses the write (permissions, a full disk, a file-size limit).
    """
    # a URL given as text, too, is one: never a local folder named 's3:'
    final = as_location(path) if isinstance(path, (str, ObjectUrl)) else Path(path)
    if isinstance(final, ObjectUrl):
        with remote_output(final, overwrite=overwrite) as temporary:
            yield temporary
        return
    check_output_path(final, overwrite=overwrite)
    temporary = final.with_name(f".{final.name}.partial-{os.getpid()}")
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        yield temporary
        os.replace(temporary, final)
    except Exception as err:
        refused = None if isinstance(err, OtasError) else _write_error(err, final, temporary)
        if refused is None:
            raise
        raise OutputError(_describe_write_error(refused, final, temporary)) from err
    finally:
        with contextlib.suppress(OSError):
            temporary.unlink()


def _write_error(err: BaseException, final: Path, temporary: Path) -> OSError | None:
    """The OSError behind ``err`` (directly, or re-raised by a writer thread) that refused writing
    this output, if any."""
    ours = {str(final), str(temporary), *map(str, final.parents)}
    seen: set[int] = set()
    cause: BaseException | None = err
    while cause is not None and id(cause) not in seen:
        seen.add(id(cause))
        if isinstance(cause, OSError) and cause.errno in _WRITE_ERRNOS:
            if cause.filename is None or str(cause.filename) in ours:
                return cause
        cause = cause.__cause__ or cause.__context__
    return None


def _describe_write_error(err: OSError, final: Path, temporary: Path) -> str:
    reason = err.strerror or os.strerror(err.errno or 0)
    if err.errno == errno.EFBIG:
        reason += ": the file-size limit (ulimit -f) was reached"
    where = "" if err.filename in (None, str(final), str(temporary)) else f" ({err.filename})"
    return f"{final}: cannot be written: {reason}{where}"
