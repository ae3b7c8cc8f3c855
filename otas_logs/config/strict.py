"""Strict conversion of parsed TOML tables into frozen dataclasses.

Unknown keys and wrong types are errors that name the file and the dotted key, so a typo in a
preset never silently falls back to a default. Every float key must be finite: TOML spells
``nan`` and ``inf``, and no setting means anything with them (a NaN threshold compares false
everywhere, a NaN tolerance never converges).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any, TypeVar

from otas_logs.errors import PipelineConfigError

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

__all__ = ["Origin", "from_table"]

T = TypeVar("T", bound="DataclassInstance")

# Maps a dotted key to where its value came from ("small.toml", "--set alignment.clusters=8").
Origin = Callable[[str], str]

_TYPE_WORDS = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}


def from_table(cls: type[T], table: Mapping[str, Any], origin: Origin, prefix: str = "") -> T:
    """Build dataclass ``cls`` from ``table``; every key must be a field and every value its type."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for key in table:
        if key not in fields:
            dotted = prefix + key
            known = ", ".join(sorted(fields))
            raise PipelineConfigError(f"{origin(dotted)}: unknown key {dotted!r} (known here: {known})")
    values = {}
    for name, field in fields.items():
        dotted = prefix + name
        if name in table:
            values[name] = _convert(hints[name], table[name], origin, dotted)
        elif field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
            raise PipelineConfigError(f"{origin(dotted)}: missing key {dotted!r}")
    return cls(**values)


def _convert(hint: Any, value: Any, origin: Origin, dotted: str) -> Any:
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):  # a hint is a class, never an instance
        if not isinstance(value, Mapping):
            raise _type_error(origin, dotted, "a table", value)
        return from_table(hint, value, origin, dotted + ".")
    args = typing.get_args(hint)
    if typing.get_origin(hint) is typing.Literal:
        if isinstance(value, bool) or value not in args:
            words = [repr(a) for a in args]
            choices = words[0] if len(words) == 1 else f"{', '.join(words[:-1])} or {words[-1]}"
            raise PipelineConfigError(f"{origin(dotted)}: {dotted} must be {choices}, got {value!r}")
        return value
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _convert(inner[0], value, origin, dotted)
    if typing.get_origin(hint) is tuple:
        if not isinstance(value, list | tuple):
            raise _type_error(origin, dotted, "a list", value)
        return tuple(_convert(args[0], item, origin, f"{dotted}[{i}]") for i, item in enumerate(value))
    return _scalar(hint, value, origin, dotted)


def _scalar(hint: Any, value: Any, origin: Origin, dotted: str) -> Any:
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise _type_error(origin, dotted, _TYPE_WORDS[float], value)
        if not math.isfinite(value):
            raise _type_error(origin, dotted, "a finite number", value)
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _type_error(origin, dotted, _TYPE_WORDS[int], value)
        return value
    if hint in (str, bool):
        if not isinstance(value, hint):
            raise _type_error(origin, dotted, _TYPE_WORDS[hint], value)
        return value
    raise TypeError(f"unsupported field type {hint!r} for {dotted}")  # a bug in the dataclass, not input


def _type_error(origin: Origin, dotted: str, expected: str, value: object) -> PipelineConfigError:
    return PipelineConfigError(f"{origin(dotted)}: {dotted} must be {expected}, got {value!r}")
