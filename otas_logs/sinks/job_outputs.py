"""One job's outputs, owned together: ``annotate``, ``prompt``, ``map`` and ``query`` open theirs here.

Each output is written under a temporary name and renamed to its own when the job completes; on
any failure every temporary is removed, a recording is closed first and the writer thread stopped.
The job's provenance travels with its outputs (the recording shows it, the MCAP stores it), and
its progress is reported through the one :data:`~otas_logs.progress.Progress` factory it was given.
"""

from __future__ import annotations

import contextlib
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any, Protocol, TypeVar

from otas_logs.formats.provenance import PROVENANCE_RECORD, Provenance
from otas_logs.progress import Progress, no_progress
from otas_logs.writers.atomic import atomic_output

__all__ = ["JobOutputs"]


class _Closable(Protocol):
    def close(self) -> None: ...


R = TypeVar("R", bound=_Closable)


class JobOutputs(contextlib.ExitStack):
    """The temporaries, recording, writer and progress of one job, released in reverse order.

    Args:
        provenance: What made the outputs; a job may add to it (:meth:`add_provenance`) before it
            writes the record.
        overwrite: Whether an existing output may be replaced.
        progress: Where frames done are reported (none by default).
    """

    def __init__(self, provenance: Provenance, *, overwrite: bool, progress: Progress | None = None) -> None:
        super().__init__()
        self.provenance = provenance
        self.overwrite = overwrite
        self.recording_id = str(uuid.uuid4())
        self._progress = progress or no_progress

    def __enter__(self) -> JobOutputs:
        super().__enter__()
        return self

    def temporary(self, final: Path) -> Path:
        """The temporary name ``final`` is written under until the job completes.

        Raises:
            OutputExistsError: ``final`` exists and overwriting was not asked for.
        """
        return self.enter_context(atomic_output(final, overwrite=self.overwrite))

    def open(self, final: Path) -> IO[bytes]:
        """The temporary of ``final``, open for writing (closed before it is renamed)."""
        return self.enter_context(open(self.temporary(final), "wb"))

    def recording(self, final: Path | None, make: Callable[..., R], **options: Any) -> R | None:
        """The job's recording at ``final`` (None: none asked for), made by ``make(temporary,
        recording_id=..., provenance=..., **options)``; closed on every exit, before its temporary
        is renamed or removed."""
        if final is None:
            return None
        recording = make(
            self.temporary(final), recording_id=self.recording_id, provenance=self.provenance, **options
        )
        self.callback(recording.close)
        return recording

    def progress(self, total: int | None, what: str) -> Callable[[], None]:
        """Mark one more frame done (``total``: the frames expected, None when unknown)."""
        return self.enter_context(self._progress(total, what))

    def add_provenance(self, **fields: Any) -> None:
        """Add ``fields`` to the provenance the outputs record from now on."""
        self.provenance = self.provenance.with_fields(**fields)

    def metadata(self) -> dict[str, dict[str, str]]:
        """The MCAP metadata records of the outputs: the provenance."""
        return {PROVENANCE_RECORD: self.provenance.to_metadata()}
