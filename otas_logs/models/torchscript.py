"""The tensors of a TorchScript archive (OpenAI's CLIP ``ViT-B-16.pt``), read without running it.

``torch.jit.load`` compiles and runs the archive's TorchScript (its ``__setstate__`` methods run
while it loads), and ``torch.load(weights_only=True)`` refuses TorchScript archives. The archive is a
zip: ``data.pkl`` pickles the module tree, each tensor a view of an array stored under ``data/``.
This reader unpickles ``data.pkl`` with an unpickler whose only globals are an inert attribute
holder, an empty ``OrderedDict`` and "a view of stored array N" (checked against the array's size),
reads only that pickle, ``byteorder`` and the arrays it names (``code/`` is never looked at), and
returns every tensor by its dotted attribute path, as ``state_dict()`` names them.
"""

from __future__ import annotations

import collections
import io
import pickle
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar, cast

import torch

from otas_logs.errors import ModelLoadError, one_line

__all__ = ["is_torchscript_archive", "read_torchscript_tensors"]

MAX_PICKLE_BYTES = 64 << 20  # CLIP's module tree pickles to well under 1 MB
MAX_DEPTH = 64  # module nesting; CLIP's is under 10

_STORAGE_DTYPES = {
    "DoubleStorage": torch.float64,
    "FloatStorage": torch.float32,
    "HalfStorage": torch.float16,
    "BFloat16Storage": torch.bfloat16,
    "LongStorage": torch.int64,
    "IntStorage": torch.int32,
    "ShortStorage": torch.int16,
    "CharStorage": torch.int8,
    "ByteStorage": torch.uint8,
    "BoolStorage": torch.bool,
}


class _Refused(Exception):
    """Something the archive asks for that a tensors-only reader does not do."""


class _Attributes:
    """One TorchScript object (a module) of the archive: its attributes, nothing to call."""

    __slots__ = ("values",)
    values: dict[str, Any]

    def __new__(cls, *args: object) -> _Attributes:  # NEWOBJ calls __new__ alone
        if args:
            raise _Refused("a TorchScript object made with arguments")
        made = super().__new__(cls)
        made.values = {}
        return made


def is_torchscript_archive(path: Path) -> bool:
    """A zip whose top folder holds ``constants.pkl`` or ``code/``, as ``torch.jit.save`` writes it."""
    if not zipfile.is_zipfile(path):
        return False
    with zipfile.ZipFile(path) as archive:
        inner = [name.partition("/")[2] for name in archive.namelist()]
    return any(name == "constants.pkl" or name.startswith("code/") for name in inner)


def read_torchscript_tensors(path: Path) -> dict[str, torch.Tensor]:
    """Every tensor attribute of the archive's module tree, by dotted path; one-line errors."""
    try:
        with zipfile.ZipFile(path) as archive:
            root = _Reader(archive).load()
    except _Refused as err:
        raise ModelLoadError(f"{path}: not read as a plain TorchScript checkpoint: {err}") from err
    except Exception as err:  # a malformed pickle fails in many ways (TypeError, IndexError, ...)
        raise ModelLoadError(f"{path}: unreadable TorchScript archive: {one_line(err)[:200]}") from err
    tensors: dict[str, torch.Tensor] = {}
    _collect(root, "", tensors, set(), 0)
    return tensors


def _collect(node: object, prefix: str, out: dict[str, torch.Tensor], seen: set[int], depth: int) -> None:
    if not isinstance(node, _Attributes) or id(node) in seen or depth > MAX_DEPTH:
        return
    seen.add(id(node))  # a pickle can make cycles; the tree is walked once
    for name, value in node.values.items():
        if isinstance(value, torch.Tensor):
            out[prefix + name] = value
        else:
            _collect(value, f"{prefix}{name}.", out, seen, depth + 1)


class _Reader(pickle._Unpickler):  # the Python unpickler: its BUILD can be replaced (below)
    dispatch: ClassVar[dict[int, Callable[[pickle.Unpickler], None]]] = dict(pickle._Unpickler.dispatch)
    stack: list[Any]  # the unpickler's own (typeshed leaves it out)

    def __init__(self, archive: zipfile.ZipFile) -> None:
        self.archive = archive
        pickles = [n for n in archive.namelist() if n.count("/") == 1 and n.endswith("/data.pkl")]
        if len(pickles) != 1:
            raise _Refused(f"expected one <folder>/data.pkl, found {len(pickles)}")
        self.folder = pickles[0].partition("/")[0]
        names = set(archive.namelist())
        if f"{self.folder}/byteorder" in names and self._entry("byteorder").strip() != b"little":
            raise _Refused("a big-endian archive; only little-endian ones are read")
        self.storages: dict[str, torch.Tensor] = {}
        super().__init__(io.BytesIO(self._entry("data.pkl", limit=MAX_PICKLE_BYTES)))

    def _entry(self, name: str, *, limit: int | None = None) -> bytes:
        try:
            info = self.archive.getinfo(f"{self.folder}/{name}")
        except KeyError:
            raise _Refused(f"no {self.folder}/{name}") from None
        # torch stores its records uncompressed: a compressed one could expand without bound
        if info.compress_type != zipfile.ZIP_STORED:
            raise _Refused(f"{info.filename} is compressed (torch never compresses its records)")
        if limit is not None and info.file_size > limit:
            raise _Refused(f"{info.filename} has {info.file_size} bytes, more than {limit}")
        return self.archive.read(info)

    def find_class(self, module: str, name: str) -> Any:
        if module == "__torch__" or module.startswith("__torch__."):
            return _Attributes  # a TorchScript class: only its attributes are kept
        if module == "torch._utils" and name == "_rebuild_tensor_v2":
            return self._tensor
        if module == "torch._utils" and name == "_rebuild_parameter":
            return _parameter
        if module == "torch" and name in _STORAGE_DTYPES:
            return _STORAGE_DTYPES[name]
        if module == "collections" and name == "OrderedDict":
            return _empty_ordered_dict
        raise _Refused(f"it references {module}.{name}, which a tensors-only reader does not call")

    def persistent_load(self, pid: Any) -> torch.Tensor:
        if not (isinstance(pid, tuple) and len(pid) == 5 and pid[0] == "storage"):
            raise _Refused(f"unknown persistent record {str(pid)[:60]}")
        _, dtype, key, _location, numel = pid
        if not isinstance(dtype, torch.dtype) or not isinstance(key, str) or not _count(numel):
            raise _Refused(f"malformed storage record {str(pid)[:60]}")
        if key not in self.storages:
            data = self._entry(f"data/{key}")
            itemsize = dtype.itemsize
            if len(data) < numel * itemsize:
                raise _Refused(f"data/{key} has {len(data)} bytes, fewer than {numel} values need")
            flat = torch.frombuffer(bytearray(data), dtype=torch.uint8)[: numel * itemsize]
            self.storages[key] = flat.view(dtype)
        if self.storages[key].dtype != dtype:
            raise _Refused(f"data/{key} read as two types")
        return self.storages[key]

    def _tensor(
        self, storage: Any, offset: Any, size: Any, stride: Any, *_grad_hooks_metadata: Any
    ) -> torch.Tensor:
        """torch's ``_rebuild_tensor_v2``: a view of a stored array, in bounds (as_strided checks) and
        no larger than it (zero strides could otherwise make a terabyte of copies)."""
        if not isinstance(storage, torch.Tensor) or not any(storage is s for s in self.storages.values()):
            raise _Refused("a tensor that is not a view of a stored array")
        if not (_count(offset) and _ints(size) and _ints(stride) and len(size) == len(stride)):
            raise _Refused(f"malformed tensor record (offset {str(offset)[:20]}, size {str(size)[:60]})")
        view = storage.as_strided(tuple(size), tuple(stride), offset)
        if view.numel() > storage.numel():
            raise _Refused(f"a tensor of {view.numel()} values over a stored array of {storage.numel()}")
        return view


def _build(unpickler: pickle.Unpickler) -> None:
    """BUILD fills an :class:`_Attributes` only (the default calls any object's ``__setstate__``)."""
    stack = cast(_Reader, unpickler).stack
    state = stack.pop()
    target = stack[-1]
    if not isinstance(target, _Attributes):
        raise _Refused(f"object state for a {type(target).__name__}")
    if not isinstance(state, dict):
        raise _Refused("an object restored by its own __setstate__, code that loading would run")
    target.values.update((str(k), v) for k, v in state.items())


_Reader.dispatch[pickle.BUILD[0]] = _build


def _count(value: object) -> bool:
    return type(value) is int and value >= 0


def _ints(value: object) -> bool:
    return isinstance(value, tuple) and all(_count(v) for v in value)


def _parameter(data: object, *_grad_hooks: object) -> object:
    """torch's ``_rebuild_parameter``: the tensor itself (what ``state_dict()`` returns)."""
    if not isinstance(data, torch.Tensor):
        raise _Refused("a parameter that is not a tensor")
    return data


def _empty_ordered_dict(*args: object) -> collections.OrderedDict[Any, Any]:
    """``OrderedDict()``: what torch pickles as a tensor's (empty) backward hooks."""
    if args:
        raise _Refused("an OrderedDict with contents")
    return collections.OrderedDict()
