"""Write outputs under a temporary name and rename them only once complete.

An interrupted run (exception, Ctrl-C) leaves nothing under the final name, and an existing
output is never touched unless overwriting was asked for.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sequence
from pathlib import Path

from otas_logs.errors import OutputExistsError, UsageError

__all__ = ["atomic_output", "check_job_outputs", "check_output_path"]


def check_output_path(path: Path, *, overwrite: bool) -> None:
    """Refuse an existing output (unless ``overwrite``) or one that is a directory."""
    if path.is_dir():
        raise UsageError(f"{path}: output path is a directory")
    if path.exists() and not overwrite:
        raise OutputExistsError(f"{path}: output exists (use --overwrite to replace it)")


def check_job_outputs(
    source: Path | Sequence[Path], outputs: list[Path], *, overwrite: bool, what: str = "input log"
) -> None:
    """Before any work: no output may be an input (any part of a split log) or another output, nor
    exist unless ``overwrite``."""
    inputs = {p.resolve() for p in ([source] if isinstance(source, Path) else source)}
    for out in outputs:
        if out.resolve() in inputs:
            raise UsageError(f"{out}: output would overwrite the {what}")
        check_output_path(out, overwrite=overwrite)
    if len({out.resolve() for out in outputs}) != len(outputs):
        raise UsageError(f"the outputs {', '.join(map(str, outputs))} must name different files")


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike[str], *, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` when the block succeeds."""
    final = Path(path)
    check_output_path(final, overwrite=overwrite)
    final.parent.mkdir(parents=True, exist_ok=True)
    temporary = final.with_name(f".{final.name}.partial-{os.getpid()}")
    try:
        yield temporary
        os.replace(temporary, final)
    finally:
        with contextlib.suppress(FileNotFoundError):
            temporary.unlink()
