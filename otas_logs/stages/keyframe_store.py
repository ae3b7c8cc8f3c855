"""Keyframes waiting for their window's joint passes: in memory up to a budget, then spilled to disk.

A keyframe's record is what the joint passes read again: the encoders' native grids and its cells'
geometry (about 1 MB at 640x480 with the spatial preset, against 45 MB for its d x d float32
copies). Records are held in memory until they reach ``budget_bytes``; later ones are appended to
one file in a temporary folder (next to the output) and read back one at a time with ``pread``, so
they never count as the process's resident memory. :meth:`KeyframeStore.close` removes the folder;
the CLI raises SIGTERM and SIGHUP as exceptions, so that runs on those exits too.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, fields
from pathlib import Path
from types import TracebackType

import numpy as np

from otas_logs.errors import OutputError

__all__ = ["KeyframeRecord", "KeyframeStore"]


@dataclass(frozen=True)
class KeyframeRecord:
    vision: np.ndarray  # (h, w, C) float32: the vision encoder's native token grid
    language: np.ndarray  # (h', w', E) float32: the dense CLIP grid
    points_world_m: np.ndarray  # (d*d, 3) float32, undefined where not valid
    valid: np.ndarray  # (d*d,) bool
    colors_rgb: np.ndarray  # (d*d, 3) float32

    @property
    def nbytes(self) -> int:
        return sum(getattr(self, f.name).nbytes for f in fields(self))


_Layout = tuple[int, tuple[tuple[tuple[int, ...], np.dtype], ...]]  # offset, (shape, dtype) per field


class KeyframeStore:
    """Records in arrival order; those past the budget live in ``spill_dir`` (None: the system's
    temporary folder) until :meth:`close`."""

    def __init__(self, budget_bytes: int, spill_dir: Path | None = None) -> None:
        self.budget_bytes = max(0, budget_bytes)
        self.spill_dir = spill_dir
        self.held_bytes = 0
        self.spilled_bytes = 0  # over the store's life, every window
        self.spilled_total = 0
        self._entries: list[KeyframeRecord | _Layout] = []
        self._folder: Path | None = None
        self._fd: int | None = None

    def __len__(self) -> int:
        return len(self._entries)

    def __enter__(self) -> KeyframeStore:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, error: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    @property
    def spilled(self) -> int:
        return sum(not isinstance(e, KeyframeRecord) for e in self._entries)

    @property
    def folder(self) -> Path | None:
        """The spill folder, once something was spilled."""
        return self._folder

    def append(self, record: KeyframeRecord) -> None:
        if self.held_bytes + record.nbytes <= self.budget_bytes:
            # a copy: a record viewing its batch's arrays would keep its spilled siblings alive
            self._entries.append(KeyframeRecord(*(getattr(record, f.name).copy() for f in fields(record))))
            self.held_bytes += record.nbytes
            return
        self._entries.append(self._spill(record))

    def __iter__(self) -> Iterator[KeyframeRecord]:
        for entry in self._entries:
            yield entry if isinstance(entry, KeyframeRecord) else self._read(entry)

    def clear(self) -> None:
        """Forget every record (the window is done); the spill file is emptied, not removed."""
        self._entries, self.held_bytes = [], 0
        if self._fd is not None:
            os.ftruncate(self._fd, 0)

    def close(self) -> None:
        self._entries, self.held_bytes = [], 0
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if self._folder is not None:
            shutil.rmtree(self._folder, ignore_errors=True)
            self._folder = None

    def _spill(self, record: KeyframeRecord) -> _Layout:
        if self._fd is None:
            self._open()
        assert self._fd is not None  # opened just above
        offset = os.lseek(self._fd, 0, os.SEEK_END)
        arrays = [np.ascontiguousarray(getattr(record, f.name)) for f in fields(record)]
        try:
            for array in arrays:
                data = memoryview(array.tobytes())
                while data:  # a short write (a filling disk) goes on where it stopped
                    data = data[os.write(self._fd, data) :]
        except OSError as err:
            raise OutputError(f"{self._folder}: cannot spill keyframes to disk: {err.strerror}") from err
        self.spilled_bytes += record.nbytes
        self.spilled_total += 1
        return offset, tuple((a.shape, a.dtype) for a in arrays)

    def _open(self) -> None:
        parent = self.spill_dir if self.spill_dir is not None else Path(tempfile.gettempdir())
        try:
            self._folder = Path(tempfile.mkdtemp(prefix=".otas-spill-", dir=parent))
            self._fd = os.open(self._folder / "keyframes.bin", os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o600)
        except OSError as err:
            raise OutputError(f"{parent}: cannot create a folder to spill keyframes to: {err}") from err

    def _read(self, layout: _Layout) -> KeyframeRecord:
        assert self._fd is not None  # a spilled entry exists only with the file open
        offset, parts = layout
        arrays = []
        for shape, dtype in parts:
            size = int(np.prod(shape)) * dtype.itemsize
            data = bytearray(size)  # writable, as torch.from_numpy wants
            if os.preadv(self._fd, [data], offset) != size:
                raise OutputError(f"{self._folder}: the spilled keyframes were truncated")
            arrays.append(np.frombuffer(data, dtype=dtype).reshape(shape))
            offset += size
        return KeyframeRecord(*arrays)
