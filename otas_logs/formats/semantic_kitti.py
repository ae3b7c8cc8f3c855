"""SemanticKITTI scan and label files read back (``eval --format semantickitti``, tests).

The layout is the one ``label`` writes (:mod:`otas_logs.sinks.semantic_kitti`) and SemanticKITTI
and RELLIS-3D ship: a file read back is input, so its size must hold whole values.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from otas_logs.errors import SchemaError

__all__ = ["read_label_file", "read_scan_file"]


def read_scan_file(path: Path) -> np.ndarray:
    """A ``.bin`` scan as (N, 4) float32 x y z intensity."""
    data = _read(path, "<f4")
    if data.size % 4:
        raise SchemaError(f"{path}: {data.size} floats, not a multiple of 4 (x y z intensity)")
    return data.reshape(-1, 4)


def read_label_file(path: Path) -> np.ndarray:
    """A ``.label`` file's semantic classes (the low 16 bits), (N,) uint16."""
    return (_read(path, "<u4") & 0xFFFF).astype(np.uint16)


def _read(path: Path, dtype: str) -> np.ndarray:
    try:
        size = path.stat().st_size
        if size % np.dtype(dtype).itemsize:
            raise SchemaError(f"{path}: {size} bytes, not whole {np.dtype(dtype).itemsize}-byte values")
        return np.fromfile(path, dtype=dtype)
    except OSError as err:
        raise SchemaError(f"{path}: cannot read ({err.strerror or err})") from err
